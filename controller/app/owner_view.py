"""The owner's mode on MQTT, as the daemon serves it: requests in on `…/controller/mode/set`
(paho's thread), the retained `…/controller/mode` out, and the extra ticks that make a change
or an expiry take effect at once (docs/ARCHITECTURE.md, "The owner's mode"). The rules are in
core/owner_mode.py, the mode as the loop applies it in owner_override.py.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

from controller.adapters.mqtt.session import MqttSession
from controller.app.owner_override import OwnerOverride
from controller.app.ports import Metrics
from controller.app.scheduler import SimClockTicker, SystemTicker
from controller.errors import StateFileError
from controller.wire.messages import PayloadError, parse_mode_request

__all__ = ["OwnerView"]

log = logging.getLogger(__name__)


class OwnerView:
    """The owner's mode on MQTT: requests in (`…/controller/mode/set`, paho's thread), the
    retained `…/controller/mode` out, and the extra ticks that make a change (or an expiry)
    take effect at once. A bad request is refused with a typed error, logged once per kind of
    problem, counted, and changes nothing; a retained request is refused too, because the
    broker would replay it on every reconnect as a new change."""

    def __init__(self, owner: OwnerOverride, metrics: Metrics, session: MqttSession) -> None:
        self.owner = owner
        self.metrics = metrics
        self.session = session
        self._shown: str | None = None
        self._lock = threading.Lock()
        self._logged: set[str] = set()
        self._ticker: SimClockTicker | SystemTicker | None = None
        self._clock: Callable[[], float] = time.time

    def bind(self, ticker: SimClockTicker | SystemTicker, clock: Callable[[], float]) -> None:
        """Start listening (before the session connects): requests in, the retained mode
        out on every connect; schedule a loaded mode's expiry."""
        self._ticker, self._clock = ticker, clock
        self.session.subscribe(self.session.topics.mode_set, self.request, role="mode_set")
        self.session.on_connect("mode", lambda: self._publish(self._clock()))
        expiry = self.owner.next_expiry_utc(clock())
        if expiry is not None:
            ticker.run_at(expiry)

    def request(self, payload: bytes, retained: bool) -> None:
        """A mode request from the broker (paho's thread). An empty payload is the owner
        clearing a retained request, not a request."""
        if not payload:
            return
        now_utc = self._clock()
        try:
            if now_utc <= 0:  # a replay's controller before the first clock message
                raise PayloadError(
                    "mode request rejected: the simulated clock has not started yet", "no_clock"
                )
            if retained:
                raise PayloadError(
                    "mode request rejected: retained (publish mode changes without retain; "
                    "clear this one with mosquitto_pub -r -n -t "
                    f"{self.session.topics.mode_set})"
                )
            mode = self.owner.change(parse_mode_request(payload), now_utc)
        except (PayloadError, StateFileError) as error:
            kind = "retained" if retained else "payload"
            self.metrics.owner_mode_refused(kind)
            # once per kind of problem (a field, `expiry`…), never per text: 200 different
            # expiries are one warning, and the set stays as small as the list of kinds
            problem = kind if retained else getattr(error, "kind", type(error).__name__)
            if problem not in self._logged:
                self._logged.add(problem)
                log.warning("%s (repeats of this kind are only counted)", error)
            return
        self.metrics.owner_mode_set(mode, changed=True)
        self.refresh(now_utc)
        assert self._ticker is not None
        self._ticker.run_soon()
        if mode.until_utc is not None:
            self._ticker.run_at(mode.until_utc)

    def refresh(self, now_utc: float) -> None:
        """Publish `…/controller/mode` when what it shows has changed (a change, an expiry)."""
        with self._lock:  # paho's thread (a change) and the tick (an expiry) both call it
            mode = self.owner.mode
            shown = f"{mode.revision}:{mode.in_force(now_utc)}"
            # the payload is built only on a change, not at every tick; one paho's queue
            # refused is not shown, so the next tick tries again
            if shown != self._shown and self._publish(now_utc):
                self._shown = shown

    def _publish(self, now_utc: float) -> bool:
        """The mode in force on `…/controller/mode`, retained, QoS 1; False when paho refused
        it (queue full), so the caller does not take it as shown. While disconnected paho
        queues it, and every connect republishes the mode anyway."""
        payload = self.owner.state(now_utc).to_json()
        return self.session.publish(self.session.topics.mode, payload, queued=True)
