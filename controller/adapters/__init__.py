"""Adapters: one sub-package per outside system (comed/, mqtt/, prometheus/, systemd/, policy/),
and the registry that picks them by setting. See docs/ARCHITECTURE.md."""
