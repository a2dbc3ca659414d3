"""The control loop's real stack for tests: mosquitto, the ComEd stand-in on 127.0.0.1, SQLite
and SB3 built by the daemon's own `build`, with an injected clock (`Clock`). Shared by the
loop tests; the `stack` and `recorded` fixtures that use it live in tests/conftest.py."""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from controller.app.control_loop import ControlLoop
from controller.core.prices import HourlyPriceSeries
from controller.core.prints import PricePoint
from controller.daemon import Parts, build
from controller.settings import load_settings
from controller.wire.messages import BatteryState
from simulator.world.comed_api import ComedApiServer
from tests.conftest import Broker, Subscriber, wait_until

JUNE_10 = datetime(2024, 6, 10, 5, tzinfo=UTC)  # local midnight, America/Chicago (CDT)


@dataclass
class Clock:
    """The injected clock shared by the fixture server, the metrics and the test."""

    now: datetime

    def epoch(self) -> float:
        return self.now.timestamp()


@dataclass
class Stack:
    loop: ControlLoop
    parts: Parts
    server: ComedApiServer
    clock: Clock
    subscriber: Subscriber
    prefix: str

    def publish_state(
        self, charge_kwh: float, as_of: datetime | None = None, applied: str | None = None
    ) -> None:
        state = BatteryState.model_validate(
            {
                "schema": 1,
                "charge_kwh": charge_kwh,
                "capacity_kwh": 13.5,
                "max_energy_per_hour_kwh": 5.0,
                "mode": "idle",
                "applied_decision_id": applied,
                "as_of_utc": as_of or self.clock.now,
            }
        )
        self.subscriber.publish(f"{self.prefix}/battery/state", state.to_json())
        link = self.parts.link
        assert link is not None
        wait_until(
            lambda: (s := link.latest_state()) is not None and s.as_of_utc == state.as_of_utc,
            5,
            "battery state delivery",
        )

    def command(self) -> dict[str, Any] | None:
        raw = self.subscriber.last(f"{self.prefix}/battery/command")
        return None if raw is None else json.loads(raw)

    def close(self) -> None:
        self.server.stop()
        assert self.parts.session is not None
        self.parts.session.stop()
        self.parts.close()

    def metric(self, name: str, **labels: str) -> float | None:
        value = self.parts.metrics.registry.get_sample_value(name, labels or None)
        return value


def make_stack(
    tmp: Path,
    broker: Broker,
    subscriber: Subscriber,
    bundle: Path,
    points: list[PricePoint],
    clock: Clock,
    fault: Any = None,
    day_ahead: HourlyPriceSeries | None = None,
    **comed: object,
) -> Stack:
    server = ComedApiServer(points, now_utc=clock.epoch, fault=fault, day_ahead=day_ahead).start()
    settings = load_settings(
        None,
        site_id="test",
        state_dir=tmp / "state",
        mqtt={"host": broker.host, "port": broker.port},
        comed={
            "base_url": server.base_url,
            "backoff_s": 0,
            "max_attempts": 2,
            "read_timeout_s": 0.5,
            **comed,
        },
        policy={"model_dir": str(bundle)},
    )
    parts = build(settings, clock=clock.epoch)
    assert parts.session is not None
    parts.session.start()
    assert parts.session.connected.wait(5)
    return Stack(parts.loop, parts, server, clock, subscriber, settings.topic_prefix)
