"""The accounts of deploy/mosquitto.acl as MQTT clients: password files, a client per
account, and the payloads the ACL check publishes with them (see acl_check.py)."""

from __future__ import annotations

import contextlib
import json
import secrets
import shutil
import subprocess
import threading
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt

from controller.core.timestamps import HOUR_S, floor_hour
from controller.wire.messages import BatteryCommand, PayloadError, parse_state
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import make_client
from simulator.world.realtime_battery import RealtimeBattery

__all__ = [
    "AccountClient",
    "RecordingBattery",
    "applied_id_of",
    "command_now",
    "decision_id_of",
    "write_password_file",
]

ACCOUNTS = ("controller", "battery", "dashboard", "home-assistant", "other")


@dataclass
class AccountClient:
    """A plain client logged in as one account, recording what it receives by topic."""

    client: mqtt.Client
    connected: threading.Event = field(default_factory=threading.Event)
    subscribed: threading.Event = field(default_factory=threading.Event)
    messages: list[tuple[str, bytes]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    @classmethod
    def connect(
        cls, settings: MqttSettings, client_id: str, subscribe: str | None, timeout_s: float
    ) -> AccountClient:
        """Log in (and subscribe), waiting at most `timeout_s` for each; a refused login
        leaves `connected` clear rather than raising, so a probe reports it as lost traffic."""
        rec = cls(make_client(settings, client_id, will_topic=None))

        def on_connect(c: mqtt.Client, u: Any, f: Any, reason: Any, p: Any) -> None:
            if reason.is_failure:
                return
            rec.connected.set()
            if subscribe is not None:
                c.subscribe(subscribe, qos=1)

        def on_message(c: mqtt.Client, u: Any, message: mqtt.MQTTMessage) -> None:
            with rec.lock:
                rec.messages.append((message.topic, bytes(message.payload)))

        rec.client.on_connect = on_connect
        rec.client.on_subscribe = lambda c, u, mid, codes, p: rec.subscribed.set()
        rec.client.on_message = on_message
        rec.client.connect(settings.host, settings.port)
        rec.client.loop_start()
        rec.connected.wait(timeout_s)
        if subscribe is not None:
            rec.subscribed.wait(timeout_s)
        return rec

    def payloads(self, topic: str) -> list[bytes]:
        """Everything received on `topic`, oldest first."""
        with self.lock:
            return [payload for t, payload in self.messages if t == topic]

    def publish(self, topic: str, payload: bytes, timeout_s: float) -> None:
        """Retained, QoS 1; returns once the broker acknowledged it (or the deadline passed)."""
        info = self.client.publish(topic, payload, qos=1, retain=True)
        # not connected or queue full: the probe simply did not go out
        with contextlib.suppress(RuntimeError, ValueError):
            info.wait_for_publish(timeout_s)

    def close(self) -> None:
        """Disconnect cleanly (no will) and stop the network thread."""
        self.client.disconnect()
        self.client.loop_stop()


class RecordingBattery(RealtimeBattery):
    """The simulated battery, also noting every command that reaches its client."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.received: list[str] = []
        super().__init__(*args, **kwargs)

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        self.received.append(decision_id_of(bytes(message.payload)) or "<unparsable>")
        super()._on_message(client, userdata, message)


def write_password_file(path: Path, accounts: tuple[str, ...] = ACCOUNTS) -> dict[str, str]:
    """A mosquitto password file with a fresh random password per account (returned)."""
    if shutil.which("mosquitto_passwd") is None:
        raise RuntimeError("mosquitto_passwd not found: apt-get install mosquitto")
    passwords = {account: secrets.token_urlsafe(16) for account in accounts}
    path.unlink(missing_ok=True)
    for index, (account, password) in enumerate(passwords.items()):
        create = ["-c"] if index == 0 else []
        subprocess.run(
            ["mosquitto_passwd", *create, "-b", str(path), account, password],
            check=True,
            capture_output=True,
        )
    path.chmod(0o644)  # the broker reads it after dropping to the mosquitto user
    return passwords


def decision_id_of(payload: bytes) -> str | None:
    """The `decision_id` of a command payload (None if it is not one)."""
    try:
        value = json.loads(payload).get("decision_id")
    except (ValueError, AttributeError):
        return None
    return value if isinstance(value, str) else None


def applied_id_of(payload: bytes) -> str | None:
    """The `applied_decision_id` of a battery state payload (None if it is not one)."""
    try:
        return parse_state(payload).applied_decision_id
    except PayloadError:
        return None


def command_now(now_s: float, action: str, decision_id: str) -> BatteryCommand:
    """A command the battery would apply now: this hour, valid to its end, unique id."""
    hour = floor_hour(int(now_s))
    return BatteryCommand.model_validate(
        {
            "schema": 1,
            "hour_start_utc": datetime.fromtimestamp(hour, UTC),
            "action": action,
            "decision_id": decision_id,
            "issued_at_utc": datetime.fromtimestamp(now_s, UTC),
            "valid_until_utc": datetime.fromtimestamp(hour + HOUR_S, UTC),
            "reason": "policy",
            "model_id": "acl-check",
        }
    )
