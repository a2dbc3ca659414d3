"""The MQTT wire beside the message formats (messages.py): topic names under one prefix, and
the one paho client factory every MQTT party uses — the controller's session, the Powerwall
bridge, the simulated battery and the replay (docs/ARCHITECTURE.md lists the topics)."""

from __future__ import annotations

import contextlib
import logging
import socket
import ssl
import threading
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from controller.wire.mqtt_settings import MqttSettings

__all__ = ["Topics", "loop_alive", "make_client"]

log = logging.getLogger(__name__)


class Topics:
    """Topic names under one prefix (docs/ARCHITECTURE.md)."""

    def __init__(self, prefix: str) -> None:
        self.prefix = prefix.rstrip("/")
        self.command = f"{self.prefix}/battery/command"
        self.state = f"{self.prefix}/battery/state"
        self.battery_availability = f"{self.prefix}/battery/availability"
        self.controller_availability = f"{self.prefix}/controller/availability"
        self.decision = f"{self.prefix}/controller/decision"
        self.status = f"{self.prefix}/controller/status"
        """What an owner's dashboard shows (controller/app/status.py), retained."""
        self.mode = f"{self.prefix}/controller/mode"
        """The owner's mode in force (messages.ModeState), retained."""
        self.mode_set = f"{self.prefix}/controller/mode/set"
        """The owner's mode requests (messages.ModeRequest): the one topic Home Assistant
        writes."""
        self.sim_clock = f"{self.prefix}/sim/clock"
        self.sim_ack = f"{self.prefix}/sim/ack"
        """The controller's "done with that clock message" (lockstep replay only)."""


def make_client(settings: MqttSettings, client_id: str, will_topic: str | None) -> mqtt.Client:
    """A configured paho client (credentials, TLS, will, bounded queue, backoff)."""
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=client_id, protocol=mqtt.MQTTv311)
    if settings.username:
        password = settings.password.get_secret_value() if settings.password else None
        client.username_pw_set(settings.username, password)
    if settings.tls:
        client.tls_set(
            ca_certs=str(settings.ca_file) if settings.ca_file else None,
            certfile=str(settings.cert_file) if settings.cert_file else None,
            keyfile=str(settings.key_file) if settings.key_file else None,
            cert_reqs=ssl.CERT_REQUIRED,
        )
    if will_topic is not None:
        client.will_set(will_topic, "offline", qos=1, retain=True)
    client.max_queued_messages_set(settings.max_queued_messages)
    client.reconnect_delay_set(min_delay=1, max_delay=60)
    client.on_socket_open = _disable_nagle
    client.on_connect_fail = lambda c, userdata: log.error(
        "MQTT connection to %s:%s failed (broker down, TLS or network); retrying with backoff",
        settings.host,
        settings.port,
    )
    return client


def _disable_nagle(client: mqtt.Client, userdata: Any, sock: Any) -> None:
    """TCP_NODELAY on every new socket: small MQTT packets go out at once instead of waiting
    for a delayed ACK (~40 ms per exchange, which would dominate a lockstep replay)."""
    if isinstance(sock, socket.socket):
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)


def loop_alive(client: mqtt.Client) -> bool:
    """Whether paho's network thread is running (for the systemd watchdog)."""
    thread = getattr(client, "_thread", None)
    return isinstance(thread, threading.Thread) and thread.is_alive()
