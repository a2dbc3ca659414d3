"""MQTT adapter (paho-mqtt 2.x, VERSION2 callbacks) for the controller.

- `connect_async` + `loop_start`: the first connection is retried too; reconnects back off
  1 s → 60 s without operator action.
- last will `offline` and retained `online` on `…/controller/availability`; `offline` is
  published by hand before a clean disconnect (the will is not sent then);
- `…/battery/state` is subscribed in `on_connect`, so the subscription survives reconnects;
- commands are retained, QoS 1; the in-memory queue is bounded;
- callbacks run in paho's thread and never block: a state payload is parsed, validated (its
  shape here, its values against the profile's battery by `state_check`) and stored; a bad one
  is counted, logged once per kind of problem until a good one arrives, and the previous state
  stays;
- every callback is a boundary: an exception escaping a paho callback ends paho's network
  thread, and the daemon would go deaf while still looking connected. Whatever one message
  raises is caught, counted (`on_message_dropped`), logged once per kind, and the message
  dropped.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import paho.mqtt.client as mqtt

from controller.wire.messages import (
    BatteryCommand,
    BatteryState,
    PayloadError,
    SimClock,
    parse_sim_clock,
    parse_state,
)
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics, loop_alive, make_client

log = logging.getLogger(__name__)


def _topic_of(message: mqtt.MQTTMessage) -> str:
    """The topic, or "" when it is not UTF-8 (paho's `topic` raises then)."""
    try:
        return str(message.topic)
    except UnicodeDecodeError:
        return ""


@dataclass(frozen=True)
class Discovery:
    """A retained announcement for a home-automation hub (Home Assistant's MQTT discovery):
    published on every connect and again whenever the hub's birth topic says `online`."""

    topic: str
    payload: str
    birth_topic: str


class ControllerBus:
    """The controller's MQTT session: publishes commands, receives battery state.

    `announce=False` (decide-once) leaves `…/controller/availability` and the last will to the
    daemon, so a one-off run never marks the running controller offline.
    """

    def __init__(
        self,
        settings: MqttSettings,
        topics: Topics,
        client_id: str,
        on_state_rejected: Callable[[], None] = lambda: None,
        on_connection: Callable[[bool], None] = lambda connected: None,
        announce: bool = True,
        on_sim_clock: Callable[[SimClock], None] | None = None,
        state_check: Callable[[BatteryState], str | None] = lambda state: None,
        on_state: Callable[[BatteryState], None] = lambda state: None,
        discovery: Discovery | None = None,
        on_message_dropped: Callable[[str, str], None] = lambda topic, error: None,
    ) -> None:
        self.settings = settings
        self._on_message_dropped = on_message_dropped
        self._stopping = False
        """Set by `stop`: the disconnect that follows is ours, not a failure to report."""
        self._logged_drops: set[tuple[str, str]] = set()
        self.topics = topics
        self._state: BatteryState | None = None
        self._lock = threading.Lock()
        self._on_state_rejected = on_state_rejected
        self._on_connection = on_connection
        self.connected = threading.Event()
        self.state_received = threading.Event()
        self._state_check = state_check
        self._on_state = on_state
        self._logged_rejections: set[str] = set()
        self.announce = announce
        self._on_sim_clock = on_sim_clock
        self.discovery = discovery
        self.on_mode_request: Callable[[bytes, bool], None] | None = None
        """Set by the daemon before `start` (payload, retained): the owner's mode requests."""
        self.mode_state: Callable[[], bytes] | None = None
        """The retained `…/controller/mode` payload, published on every connect."""
        self.client = make_client(
            settings, client_id, topics.controller_availability if announce else None
        )
        self.client.on_connect = self._guarded("connect", self._on_connect)
        self.client.on_disconnect = self._guarded("disconnect", self._on_disconnect)
        self.client.on_message = self._on_message

    def start(self) -> None:
        """Connect in the background (retries until the broker is there)."""
        self.client.connect_async(
            self.settings.host, self.settings.port, keepalive=self.settings.keepalive_s
        )
        self.client.loop_start()

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            log.error(
                "MQTT broker refused the connection: %s (check username/password/TLS)", reason_code
            )
            return
        if self.announce:
            client.publish(self.topics.controller_availability, "online", qos=1, retain=True)
        client.subscribe(self.topics.state, qos=1)
        if self.discovery is not None:
            client.subscribe(self.discovery.birth_topic, qos=1)
        if self._on_sim_clock is not None:
            client.subscribe(self.topics.sim_clock, qos=1)
        if self.on_mode_request is not None:
            client.subscribe(self.topics.mode_set, qos=1)
        self.connected.set()  # before the optional announcements: one of them failing must
        self._on_connection(True)  # not leave a link that says `online` and refuses commands
        log.info("MQTT connected to %s:%s", self.settings.host, self.settings.port)
        if self.discovery is not None:
            self._announce("discovery", self.publish_discovery)
        mode_state = self.mode_state
        if mode_state is not None:
            self._announce("mode", lambda: self.publish_mode(mode_state()))

    def _announce(self, what: str, publish: Callable[[], object]) -> None:
        """One optional publish on connect, behind its own boundary."""
        try:
            publish()
        except Exception as error:
            self._dropped(f"connect_{what}", error)

    def _on_disconnect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        self.connected.clear()
        self._on_connection(False)
        if reason_code.is_failure and not self._stopping:  # our own disconnect is no failure
            log.warning("MQTT disconnected (%s); paho reconnects with backoff", reason_code)

    def _guarded(self, role: str, callback: Callable[..., None]) -> Callable[..., None]:
        """`callback` behind the boundary (see the module's docstring)."""

        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as error:
                self._dropped(role, error)

        return guarded

    def _dropped(self, role: str, error: Exception) -> None:
        """Count a callback that raised, and log it once per (topic role, error type)."""
        kind = (role, type(error).__name__)
        self._on_message_dropped(*kind)
        if kind not in self._logged_drops:
            self._logged_drops.add(kind)
            log.error(
                "MQTT %s handler raised %s; dropped (repeats of this kind are only counted)",
                role,
                kind[1],
                exc_info=error,
            )

    def _role(self, topic: str) -> str:
        """A message's topic as one of a fixed set of names (metric labels must stay few)."""
        t = self.topics
        roles = {t.state: "state", t.mode_set: "mode_set", t.sim_clock: "sim_clock"}
        if self.discovery is not None:
            roles[self.discovery.birth_topic] = "birth"
        return roles.get(topic, "other")

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        """paho's message callback: the boundary round one message's handling."""
        try:
            self._dispatch(message)
        except Exception as error:
            self._dropped(self._role(_topic_of(message)), error)

    def _dispatch(self, message: mqtt.MQTTMessage) -> None:
        if message.topic == self.topics.sim_clock and self._on_sim_clock is not None:
            if not message.payload:  # a replay clearing its retained clock: no time at all
                return
            try:
                self._on_sim_clock(parse_sim_clock(bytes(message.payload)))
            except PayloadError as error:
                log.warning("%s", error)
            return
        if message.topic == self.topics.mode_set and self.on_mode_request is not None:
            self.on_mode_request(bytes(message.payload), bool(message.retain))
            return
        if self.discovery is not None and message.topic == self.discovery.birth_topic:
            if bytes(message.payload) == b"online":
                self.publish_discovery()  # HA (re)started: it asks for the config again
            return
        if message.topic != self.topics.state:
            return
        try:
            state = parse_state(bytes(message.payload))
            problem = self._state_check(state)
            if problem:
                kind = problem.split(" ")[0].rstrip(":")
                raise PayloadError(f"battery state rejected: {problem}", kind)
        except PayloadError as error:
            self._on_state_rejected()
            kind = error.kind
            if kind not in self._logged_rejections:  # a spoofer repeating itself: log once
                self._logged_rejections.add(kind)
                log.warning("%s (further rejections of this kind are only counted)", error)
            return
        with self._lock:
            self._state = state
        self._logged_rejections.clear()
        self.state_received.set()
        self._on_state(state)

    def wait_ready(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """Wait until connected and a valid (retained) battery state is in, or the timeout.

        `stop` ends the wait early (SIGTERM during start-up). True when both arrived.
        """
        deadline = time.monotonic() + timeout_s
        for event in (self.connected, self.state_received):
            while not event.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
                if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
                    return False
        return True

    def latest_state(self) -> BatteryState | None:
        """The last valid battery state (None before the first)."""
        with self._lock:
            return self._state

    def publish_command(self, command: BatteryCommand) -> bool:
        """Retained, QoS 1. False when not connected or the queue is full (paho keeps a
        queued message and sends it after reconnecting; the retry tick republishes anyway)."""
        info = self.client.publish(self.topics.command, command.to_json(), qos=1, retain=True)
        return info.rc == mqtt.MQTT_ERR_SUCCESS and self.connected.is_set()

    def publish_decision(self, record: dict[str, object]) -> None:
        """The decision record, retained, QoS 1."""
        self.client.publish(self.topics.decision, json.dumps(record), qos=1, retain=True)

    def publish_discovery(self) -> None:
        """Home Assistant's device config, retained, QoS 1."""
        assert self.discovery is not None
        self.client.publish(self.discovery.topic, self.discovery.payload, qos=1, retain=True)

    def publish_status(self, status: dict[str, object]) -> None:
        """The controller's status (controller/app/status.py), retained, QoS 1."""
        self.client.publish(self.topics.status, json.dumps(status), qos=1, retain=True)

    def publish_mode(self, payload: bytes) -> bool:
        """The owner's mode in force (`…/controller/mode`), retained, QoS 1; False when paho
        refused it (queue full), so the caller does not take it as shown. While disconnected
        paho queues it, and `_on_connect` republishes the mode anyway."""
        info = self.client.publish(self.topics.mode, payload, qos=1, retain=True)
        return info.rc != mqtt.MQTT_ERR_QUEUE_SIZE  # NO_CONN: queued, sent on reconnect

    def publish_sim_ack(self, now: datetime) -> None:
        """`…/sim/ack` (QoS 1, not retained): the tick for simulated time `now` is over without
        a command (pending, or failed). The replay then moves on at once instead of waiting out
        the attempt (a slot idling on a feed gap cost it two real seconds each)."""
        payload = SimClock.model_validate({"schema": 1, "now_utc": now}).to_json()
        self.client.publish(self.topics.sim_ack, payload, qos=1, retain=False)

    def loop_alive(self) -> bool:
        """Whether paho's network thread is running."""
        return loop_alive(self.client)

    def stop(self, timeout_s: float = 3.0) -> None:
        """Publish `offline`, wait for it, disconnect, stop the loop.

        When paho's network thread has died (the daemon stops because of it), the network
        loop is run here by hand for the last messages: `offline` must still reach the broker.
        """
        self._stopping = True
        manual = not self.loop_alive()
        if manual:  # whatever killed the thread must not run again: no more messages handled
            self.client.on_message = None
        if self.announce and self.connected.is_set():
            info = self.client.publish(
                self.topics.controller_availability, "offline", qos=1, retain=True
            )
            try:
                if manual:
                    self._pump(info.is_published, timeout_s)
                info.wait_for_publish(timeout=0 if manual else timeout_s)
            except (RuntimeError, ValueError):
                log.warning("could not publish offline before disconnecting")
        self.client.disconnect()
        if manual:
            self._pump(lambda: False, 0.2)
        self.client.loop_stop()

    def _pump(self, done: Callable[[], bool], timeout_s: float) -> None:
        """Run paho's network loop in this thread until `done()` or the timeout."""
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            try:
                if self.client.loop(timeout=0.05) == mqtt.MQTT_ERR_NO_CONN:
                    return  # no socket: the broker has sent the last will (`offline`)
            except Exception:  # the socket may be gone too: the last will says offline then
                return
