# Grafana provisioning: the Prometheus that scrapes the controller's /metrics (deploy/README or
# the README's "Dashboard" section). Copy to /etc/grafana/provisioning/datasources/.
apiVersion: 1
datasources:
  - name: Prometheus
    uid: rtp-battery-prometheus
    type: prometheus
    access: proxy
    url: http://127.0.0.1:9090
    isDefault: true
