"""Prometheus metrics on their own registry."""
