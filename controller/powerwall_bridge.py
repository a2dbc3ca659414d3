"""`rtp-battery bridge powerwall`: the Powerwall on MQTT, in the battery's place — the bridge's
composition root, beside the daemon (it composes the Powerwall adapter, the MQTT wire and its
exporter).

It logs in to the broker as the battery (ACL account `battery`: it reads commands, writes the
state and its availability, last will `offline`), applies each command through the bridge's
rules (bridge.py), publishes the state read from the gateway after each command and every
`powerwall.poll_s`, and on SIGTERM gives the Powerwall back to the owner's setting before it
says `offline`. Commands are handled on one worker thread, never on paho's. It reports into
the bridge's metrics (adapters/prometheus/bridge_metrics.py), which `serve_bridge_metrics`
puts on `metrics.host`:`powerwall.metrics_port` before the gateway is contacted.
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt

from controller.adapters.powerwall.bridge import BridgeError, OwnerSetting, PowerwallBridge
from controller.adapters.prometheus.bridge_metrics import BridgeMetrics
from controller.price_files import atomic_write_text
from controller.settings import ControllerSettings
from controller.stores.client_id import install_client_id
from controller.wire.topics import Topics, make_client

__all__ = ["BridgeService", "serve_bridge_metrics"]

log = logging.getLogger(__name__)


class BridgeService:
    """The MQTT side of the bridge (see the module docstring)."""

    def __init__(
        self,
        settings: ControllerSettings,
        bridge: PowerwallBridge,
        clock: Callable[[], float] = time.time,
        metrics: BridgeMetrics | None = None,
    ) -> None:
        self.settings = settings
        self.bridge = bridge
        self.clock = clock
        self.metrics = metrics or BridgeMetrics(clock)
        bridge.on_failure = self.metrics.gateway_failed
        self.metrics.watch_forced(lambda: bridge.forced)
        self._charge_missing = False
        self.topics = Topics(settings.topic_prefix)
        self.client = make_client(
            settings.mqtt,
            settings.mqtt.client_id
            or install_client_id(
                f"rtp-battery-powerwall-{settings.site_id}", settings.state_dir / "powerwall"
            ),
            self.topics.battery_availability,
        )
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self.client.on_disconnect = self._on_disconnect
        self._commands: queue.Queue[bytes] = queue.Queue()
        self.connected = threading.Event()

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            log.error("broker refused the bridge: %s (check the battery account)", reason_code)
            return
        client.publish(self.topics.battery_availability, "online", qos=1, retain=True)
        client.subscribe(self.topics.command, qos=1)
        self.connected.set()
        self.metrics.connected.set(1)

    def _on_disconnect(self, *args: Any) -> None:
        self.connected.clear()
        self.metrics.connected.set(0)

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        self._commands.put(bytes(message.payload))

    @property
    def owner_file(self) -> Path:
        """The owner's setting while the bridge drives the gateway (removed on a clean stop)."""
        return self.settings.state_dir / "powerwall" / "owner_setting.json"

    def _remembered(self) -> OwnerSetting | None:
        try:
            data = json.loads(self.owner_file.read_text())
            return OwnerSetting(str(data["mode"]), float(data["reserve_percent"]))
        except FileNotFoundError:
            return None
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise BridgeError(
                f"{self.owner_file}: unreadable ({error}); set the Powerwall's mode and reserve "
                "in the Tesla app, then delete the file"
            ) from None

    def _remember(self, owner: OwnerSetting) -> None:
        self.owner_file.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.owner_file, json.dumps(asdict(owner)))

    def _handle(self, payload: bytes) -> None:
        """One command, counted once by its outcome; an applied one is followed by a state
        read that may fail on its own without undoing the command."""
        outcome = "failed"  # what a raising gateway call leaves

        def apply() -> bool:
            nonlocal outcome
            outcome = self.bridge.on_command(payload, self.clock())
            return True

        if not self._safely(apply):
            self._safely(lambda: self.bridge.release("a gateway call raised"))
        log.info("command: %s", outcome)
        self.metrics.command_handled(outcome)
        if outcome.startswith("applied"):
            self._poll()

    def _safely(self, call: Callable[[], bool]) -> bool:
        """Run a gateway call; an exception from the library (pypowerwall re-raises some) is
        logged and is a False, never the end of the bridge."""
        try:
            return call()
        except Exception:
            log.exception("the Powerwall gateway call failed")
            self.metrics.gateway_failed("raised")
            return False

    def _poll(self) -> None:
        """Read and publish the state; a raising read shows the charge as unknown."""

        def read_and_publish() -> bool:
            self._publish_state(self.clock())
            return True

        if not self._safely(read_and_publish):
            self.metrics.charge_read(None)

    def _publish_state(self, now_utc: float) -> None:
        state = self.bridge.poll(now_utc)
        if state is None:
            if not self._charge_missing:  # once until it comes back; the metric counts each
                log.warning(
                    "%s; no state published until it reports one (counted as no_charge)",
                    self.bridge.charge_fault or "the gateway did not report its charge",
                )
            self._charge_missing = True
            self.metrics.gateway_failed("no_charge")
            self.metrics.charge_read(None)
            return
        if self._charge_missing:
            log.info("the gateway reports its charge again")
        self._charge_missing = False
        self.metrics.charge_read(state.charge_kwh)
        info = self.client.publish(self.topics.state, state.to_json(), qos=1, retain=True)
        if info.rc == mqtt.MQTT_ERR_SUCCESS:  # refused (no connection): the age keeps growing
            self.metrics.state_published(state.as_of_utc.timestamp())

    def run(self, stop: threading.Event) -> int:
        """Until `stop`: commands as they come, the state every poll; then restore, offline."""
        owner = self.bridge.start(self._remembered())
        self._remember(owner)
        self.client.connect_async(self.settings.mqtt.host, self.settings.mqtt.port)
        self.client.loop_start()
        next_poll = 0.0
        try:
            while not stop.is_set():
                if time.monotonic() >= next_poll:
                    next_poll = time.monotonic() + self.settings.powerwall.poll_s
                    self._poll()
                try:
                    payload = self._commands.get(timeout=0.2)
                except queue.Empty:
                    continue
                self._handle(payload)
        finally:
            if self._safely(lambda: self.bridge.release("the bridge is stopping")):
                self.owner_file.unlink(missing_ok=True)  # a clean stop: nothing to restore
            info = self.client.publish(
                self.topics.battery_availability, "offline", qos=1, retain=True
            )
            if self.connected.is_set():
                info.wait_for_publish(5)
            self.client.disconnect()
            self.client.loop_stop()
        return 0


@contextlib.contextmanager
def serve_bridge_metrics(settings: ControllerSettings, metrics: BridgeMetrics) -> Iterator[None]:
    """The bridge's /metrics while the block runs (nothing when `metrics.enabled` is off).

    Entered before the gateway is contacted, so a taken port fails at once with a
    `PortBindError` naming the setting (exit 2), not after a login."""
    if not settings.metrics.enabled:
        yield
        return
    host = settings.metrics.host
    server, port = metrics.serve(host, settings.powerwall.metrics_port)
    log.info("bridge metrics on http://%s:%d/metrics", host, port)
    try:
        yield
    finally:
        server.shutdown()
        server.server_close()
