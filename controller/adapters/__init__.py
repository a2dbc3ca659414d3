"""Adapters: one sub-package per outside system (comed/, mqtt/, homeassistant/, powerwall/,
prometheus/, systemd/), each with its own settings model; controller/registry.py picks them by
setting. See docs/ARCHITECTURE.md."""
