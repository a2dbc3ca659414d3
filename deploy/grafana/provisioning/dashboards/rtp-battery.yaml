# Grafana provisioning: load the rtp-battery dashboard from /var/lib/grafana/dashboards/rtp-battery
# (copy deploy/grafana/dashboards/*.json there). Copy this file to
# /etc/grafana/provisioning/dashboards/.
apiVersion: 1
providers:
  - name: rtp-battery
    folder: rtp-battery
    type: file
    disableDeletion: false
    options:
      path: /var/lib/grafana/dashboards/rtp-battery
