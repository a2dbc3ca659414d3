# Grafana provisioning: the Prometheus that scrapes the controller's /metrics (the README's
# "For owners: a Grafana dashboard" section). Copy to /etc/grafana/provisioning/datasources/.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: rtp-battery-prometheus
    type: prometheus
    access: proxy
    url: http://127.0.0.1:9090
    isDefault: true
