"""The 5-minute loop on real stores and the ComEd stand-in, for tests: a battery state source,
the loop built on the stand-in, its ledger's rewards, and a whole day run with the bundled
`da5-fit` agent. Shared by the slot-loop, Home Assistant and report tests."""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from controller.adapters.comed.client import ComedClient
from controller.adapters.prometheus.metrics import ControllerMetrics
from controller.app.control_loop import ControlLoop, DayAheadFeed
from controller.core.guardrails import GuardrailLimits
from controller.core.intra_hour import IntraHourMarket
from controller.core.prints import PricePoint
from controller.core.profiles import Profile, get_profile
from controller.core.slots import DEFAULT_TIMING, SLOT_S
from controller.model.loader import Sb3DqnPolicy
from controller.stores.day_ahead import DayAheadStore
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore
from controller.wire.messages import BatteryState
from simulator.shared_data import REPO_ROOT
from simulator.world.comed_api import ComedApiServer, Fault

PROFILE = get_profile("da5")


@dataclass
class StateSource:
    """The battery's state as the MQTT link would hold it (set by the test each slot)."""

    state: BatteryState | None = None

    def latest_state(self) -> BatteryState | None:
        return self.state


def battery_state(charge_kwh: float, now: datetime) -> BatteryState:
    """The battery's state as it would have reported it at `now`."""
    return BatteryState.model_validate(
        {
            "schema": 1,
            "charge_kwh": charge_kwh,
            "capacity_kwh": 13.5,
            "max_energy_per_hour_kwh": 5.0,
            "mode": "idle",
            "applied_decision_id": None,
            "as_of_utc": now,
        }
    )


def loop_on_stand_in(
    tmp_path: Path,
    market: IntraHourMarket,
    policy: Sb3DqnPolicy,
    profile: Profile,
    clock: dict[str, float],
    fault: Callable[[dict[str, str]], Fault | None] | None = None,
) -> tuple[ControlLoop, StateSource, ComedApiServer]:
    """The loop at the profile's cadence on real stores, polling a ComEd stand-in of `market`
    at `clock`'s now."""
    assert market.day_ahead is not None
    points = [
        PricePoint((market.start_utc + 300 * (k + 1)) * 1000, float(v))
        for k, v in enumerate(market.prints_cents_per_kwh.ravel())
    ]
    server = ComedApiServer(
        points,
        now_utc=lambda: clock["t"],
        day_ahead=market.day_ahead,
        publication_delay_s=DEFAULT_TIMING.publication_delay_s,
        fault=fault,
    ).start()
    client = ComedClient(
        base_url=server.base_url, day_ahead_url=server.day_ahead_url, sleep=lambda s: None
    )
    source = StateSource()
    loop = ControlLoop(
        site_id="t",
        profile=profile,
        policy=policy,
        prices=client,
        store=PriceStore(tmp_path / "prices.sqlite3"),
        ledger=Ledger(tmp_path / "ledger.sqlite3"),
        sink=None,
        battery_state=source,
        metrics=ControllerMetrics(lambda: clock["t"]),
        limits=GuardrailLimits(),
        decide_by_s=150,
        day_ahead=DayAheadFeed(client, DayAheadStore(tmp_path / "day_ahead.sqlite3")),
        timing=DEFAULT_TIMING,
    )
    return loop, source, server


def slot_rewards(tmp_path: Path, first_utc: int, end_utc: int) -> list[float | None]:
    with sqlite3.connect(tmp_path / "ledger.sqlite3") as db:
        rows = db.execute(
            "SELECT reward_cents FROM decisions WHERE slot_start_utc >= ? AND slot_start_utc < ? "
            "ORDER BY slot_start_utc",
            (first_utc, end_utc),
        ).fetchall()
    return [reward for (reward,) in rows]


def run_da5_fit_model(
    tmp_path: Path, market: IntraHourMarket, first_hour: int, slots: int
) -> ControlLoop:
    """The bundled `da5-fit` agent (models/da5-fit) ticked slot by slot from `first_hour` on
    the stand-in, the battery's charge following the decided actions on the core slot battery
    (a feasible trajectory)."""
    from controller.core.slots import SlotBattery

    profile = get_profile("da5-fit")
    policy = Sb3DqnPolicy.load(REPO_ROOT / "models" / "da5-fit", profile)
    clock = {"t": 0.0}
    loop, source, server = loop_on_stand_in(tmp_path, market, policy, profile, clock)
    battery = SlotBattery(profile.battery)
    charge = 0.0
    try:
        for i in range(slots):
            start = market.hour_start_utc(first_hour) + i * SLOT_S
            clock["t"] = float(DEFAULT_TIMING.decision_utc(start))
            now = datetime.fromtimestamp(clock["t"], UTC)
            source.state = battery_state(charge, now)
            decision = loop.tick(now).decision
            assert decision is not None
            charge = battery.step(charge, decision.action).charge_kwh
    finally:
        server.stop()
    return loop
