"""MQTT (paho): the battery link — commands out, battery state in."""
