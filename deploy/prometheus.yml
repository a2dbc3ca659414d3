# Scrape config for the controller's metrics (127.0.0.1:9464 by default) and, if you run
# `rtp-battery bridge powerwall`, the bridge's (127.0.0.1:9465, [powerwall] metrics_port).
scrape_configs:
  - job_name: rtp-battery-controller
    scrape_interval: 30s
    static_configs:
      - targets: ["127.0.0.1:9464"]
  - job_name: rtp-battery-powerwall-bridge
    scrape_interval: 30s
    static_configs:
      - targets: ["127.0.0.1:9465"]
