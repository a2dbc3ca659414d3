# Scrape config for the controller's metrics (127.0.0.1:9464 by default).
scrape_configs:
  - job_name: rtp-battery-controller
    scrape_interval: 30s
    static_configs:
      - targets: ["127.0.0.1:9464"]
