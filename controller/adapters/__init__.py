"""Adapters: one module per outside system (HTTP, MQTT, SB3, Prometheus, systemd)."""
