"""The battery link on the MQTT session: commands out, battery state in (the `CommandSink` and
`BatteryStateSource` ports of controller/app/ports.py; docs/ARCHITECTURE.md).

- `…/battery/state` is subscribed on the session, so the subscription survives reconnects;
- commands and decisions are retained, QoS 1; paho's in-memory queue is bounded;
- a state payload is parsed in paho's thread, validated (its shape here, its values against
  the profile's battery by `state_check`) and stored; a bad one is counted, logged once per
  kind of problem until a good one arrives, and the previous state stays.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable

from controller.adapters.mqtt.session import MqttSession
from controller.wire.messages import BatteryCommand, BatteryState, PayloadError, parse_state

__all__ = ["MqttBatteryLink"]

log = logging.getLogger(__name__)


class MqttBatteryLink:
    """Publishes commands and decisions, keeps the battery's last valid state."""

    def __init__(
        self,
        session: MqttSession,
        *,
        on_state_rejected: Callable[[], None] = lambda: None,
        state_check: Callable[[BatteryState], str | None] = lambda state: None,
        on_state: Callable[[BatteryState], None] = lambda state: None,
    ) -> None:
        self.session = session
        self.topics = session.topics
        self.state_received = threading.Event()
        self._state: BatteryState | None = None
        self._lock = threading.Lock()
        self._on_state_rejected = on_state_rejected
        self._state_check = state_check
        self._on_state = on_state
        self._logged_rejections: set[str] = set()
        session.subscribe(self.topics.state, self._on_state_message, role="state")

    def _on_state_message(self, payload: bytes, retained: bool) -> None:
        """A `…/battery/state` message (paho's thread)."""
        try:
            state = parse_state(payload)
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
        for event in (self.session.connected, self.state_received):
            while not event.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
                if time.monotonic() >= deadline or (stop is not None and stop.is_set()):
                    return False
        return True

    def connected(self) -> bool:
        """Whether the MQTT session is connected now."""
        return self.session.connected.is_set()

    def latest_state(self) -> BatteryState | None:
        """The last valid battery state (None before the first)."""
        with self._lock:
            return self._state

    def publish_command(self, command: BatteryCommand) -> bool:
        """Retained, QoS 1. False when not connected or the queue is full (paho keeps a
        queued message and sends it after reconnecting; the retry tick republishes anyway)."""
        return self.session.publish(self.topics.command, command.to_json())

    def publish_decision(self, record: dict[str, object]) -> None:
        """The decision record, retained, QoS 1."""
        self.session.publish(self.topics.decision, json.dumps(record))
