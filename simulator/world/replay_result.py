"""What a replay earned: each step's ledger row and the summary against perfect foresight.

`step_record` books one applied step (a missed one idles); `summarize` adds the ledger up —
profit, the perfect-foresight optimum over the same hours (hourly steps, or the slot battery's
at 5-minute cadence: the exact bound of any intra-hour controller), % of optimum, hours and
missed hours (slots and missed slots) — and writes the summary JSON (docs/ARCHITECTURE.md,
the replay).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from controller.core import battery
from controller.core.home_planners import home_perfect_foresight
from controller.core.home_rollout import HomeMarket
from controller.core.intra_hour import slot_prices
from controller.core.optimum import perfect_foresight
from controller.core.slots import SlotBattery
from controller.core.timestamps import HOUR_S, floor_hour
from controller.price_files import atomic_write_text
from controller.wire.messages import BatteryCommand
from simulator.world.replay_config import ReplayConfig
from simulator.world.replay_ledger import HourRecord

__all__ = ["ReplayResult", "step_record", "summarize"]


@dataclass
class ReplayResult:
    """Summary of a replay."""

    profit_usd: float
    optimum_usd: float
    pct_of_optimum: float
    hours: int
    missed_hours: int
    ledger: str
    rejected: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    ledger_rows: list[HourRecord] = field(default_factory=list)
    slots: int | None = None
    """5-minute cadence: slots stepped (None: an hourly replay)."""
    missed_slots: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """Summary JSON."""
        slots = {"slots": self.slots, "missed_slots": self.missed_slots}
        return {
            **(slots if self.slots is not None else {}),
            "profit_usd": self.profit_usd,
            "optimum_usd": self.optimum_usd,
            "pct_of_optimum": self.pct_of_optimum,
            "hours": self.hours,
            "missed_hours": self.missed_hours,
            "ledger": self.ledger,
            "rejected_commands": self.rejected,
            "wall_s": self.wall_s,
        }


def step_record(
    start_utc: int,
    price_cents_per_kwh: float,
    command: BatteryCommand | None,
    before_kwh: float,
    result: battery.StepResult,
    reward_cents: float,
    step_s: int = HOUR_S,
) -> HourRecord:
    """The ledger row of one step (a missed step idles)."""
    return HourRecord(
        start_utc,
        price_cents_per_kwh,
        "idle" if command is None else command.action,
        "missed" if command is None else command.reason,
        "" if command is None else command.decision_id,
        before_kwh,
        result.charge_kwh,
        result.grid_kwh,
        reward_cents,
        command is None,
        step_s,
    )


def summarize(
    config: ReplayConfig,
    records: list[HourRecord],
    slot_battery: SlotBattery,
    rejected: dict[str, int],
    wall_s: float,
) -> ReplayResult:
    """The replay's result from its ledger rows; written to `config.summary_path` if set."""
    c = config
    profit_usd = sum(r.reward_cents for r in records) / 100.0
    optimum_usd = _optimum_usd(c, slot_battery)
    hours = sorted({floor_hour(r.hour_start_utc) for r in records})
    missed = {floor_hour(r.hour_start_utc) for r in records if r.missed}
    result = ReplayResult(
        profit_usd=profit_usd,
        optimum_usd=optimum_usd,
        pct_of_optimum=100 * profit_usd / optimum_usd if optimum_usd else 0.0,
        hours=len(hours),
        missed_hours=len(missed),
        ledger=str(c.ledger_path),
        rejected=dict(rejected),
        wall_s=wall_s,
        ledger_rows=records,
        slots=len(records) if c.slot_mode else None,
        missed_slots=sum(r.missed for r in records) if c.slot_mode else None,
    )
    if c.summary_path is not None:
        atomic_write_text(c.summary_path, json.dumps(result.as_dict(), indent=2) + "\n")
    return result


def _optimum_usd(config: ReplayConfig, slot_battery: SlotBattery) -> float:
    """Perfect foresight over the replayed hours: hourly steps, or — at a cadence inside the
    hour — the step battery's (the exact bound of any controller at that cadence)."""
    c = config
    window = c.series.slice_utc(
        c.series.hour_start_utc(c.first_index - 1), c.series.hour_start_utc(c.last_index)
    )
    if not c.slot_mode:
        return perfect_foresight(window, c.profile.battery, first_index=1).value_usd
    home = c.home_battery
    if home is not None and c.home_load is not None:  # the home's own bound (core/home.py)
        market = HomeMarket.over_hours(
            window.prices_cents_per_kwh,
            window.start_utc,
            c.home_load,
            c.profile.cadence,
            1,
            len(window),
        )
        return home_perfect_foresight(home, market).value_usd
    planner = slot_battery.planner()
    billed = window.prices_cents_per_kwh
    steps = slot_prices(billed[1:], slot_battery.cadence)
    return planner.solve(float(billed[0]), steps).value_usd
