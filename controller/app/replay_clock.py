"""The replay's clock on the MQTT session (lockstep replay, docs/ARCHITECTURE.md): each
`…/sim/clock` message is offered to the `SimClockTicker` (scheduler.py), and a tick that ended
without a command answers on `…/sim/ack`, so the replay moves on at once instead of waiting out
the attempt (a slot idling on a feed gap cost it two real seconds each)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import datetime

from controller.adapters.mqtt.session import Handler, MqttSession
from controller.wire.messages import PayloadError, SimClock, parse_sim_clock

__all__ = ["listen", "sim_ack"]

log = logging.getLogger(__name__)


def listen(session: MqttSession, offer: Callable[[SimClock], None]) -> None:
    """Offer each valid `…/sim/clock` message (from every connect on) to `offer`."""
    session.subscribe(session.topics.sim_clock, _clock_handler(offer), role="sim_clock")


def _clock_handler(offer: Callable[[SimClock], None]) -> Handler:
    """The `…/sim/clock` handler (paho's thread): a valid clock is offered; an empty payload
    is a replay clearing its retained clock (no time at all); a bad one is logged, dropped."""

    def handle(payload: bytes, retained: bool) -> None:
        if not payload:
            return
        try:
            clock = parse_sim_clock(payload)
        except PayloadError as error:
            log.warning("%s", error)
            return
        offer(clock)

    return handle


def sim_ack(session: MqttSession) -> Callable[[datetime], None]:
    """`…/sim/ack` (QoS 1, not retained) for a tick at simulated time `now` that is over
    without a command (pending, or failed)."""

    def ack(now: datetime) -> None:
        payload = SimClock.model_validate({"schema": 1, "now_utc": now}).to_json()
        session.publish(session.topics.sim_ack, payload, retain=False)

    return ack
