"""MQTT (paho): the controller's session (session.py) and the battery link on it — commands
out, battery state in (battery_link.py)."""
