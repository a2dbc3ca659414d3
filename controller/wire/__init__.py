"""The wire: the MQTT message formats (messages.py) and topics plus the one client factory
(topics.py), shared by the controller, the Powerwall bridge and the simulator. See
docs/ARCHITECTURE.md."""
