"""Home Assistant: MQTT discovery of the controller as one device (discovery.py)."""
