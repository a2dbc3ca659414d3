"""A real Tesla Powerwall as the battery: `rtp-battery bridge powerwall` (bridge.py, gateway.py,
service.py)."""
