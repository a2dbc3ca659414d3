"""Intra-hour baselines: the hourly day-ahead planner held for the hour, and `nowcast_mpc`.

`nowcast_mpc` re-plans every slot with the exact slot DP. Its price of the current hour is a
nowcast of the billed mean: the prints known so far plus an estimate for each unseen one —
`"last"`: the newest known print; `"last_day_ahead"`: the mean of that print and the hour's
day-ahead price (the better of the two simple rules on ComEd's 2024 prints); or any weight of
the newest print against the day-ahead price (fitted to profit by benchmarks/intra_hour.py).
Later hours are planned at their published day-ahead prices, each optionally moved by
`carry[i]` times the current hour's nowcast deviation from its day-ahead price (how far a
spike is expected to persist i+1 hours on). Which prints are known is the timing model's
(core/slots.py), so the latency is a parameter of the rollout and of the daemon, not of the rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import DecideFn
from controller.core.actions import Action
from controller.core.baselines import day_ahead_mpc
from controller.core.battery import BatterySpec
from controller.core.cadence import FIVE_MINUTES, PRINTS_PER_HOUR, Cadence
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.forecasts import known_day_ahead_run
from controller.core.intra_hour import IntraHourMarket, SlotDecideFn, SlotView, slot_prices
from controller.core.slots import SlotBattery

__all__ = [
    "ESTIMATES",
    "Estimate",
    "NowcastPlanner",
    "held_hourly",
    "hourly_day_ahead_mpc",
    "nowcast_hour_mean",
    "nowcast_mpc",
]

Estimate = Literal["last", "last_day_ahead"]
ESTIMATES: tuple[Estimate, ...] = ("last", "last_day_ahead")
ESTIMATE_WEIGHTS: dict[str, float] = {"last": 1.0, "last_day_ahead": 0.5}


def held_hourly(decide: DecideFn, market: IntraHourMarket) -> SlotDecideFn:
    """An hourly policy on the slot clock: decided in the hour's first slot, held for twelve.

    It sees the hourly means of the hours before, the last one complete: the hourly product's
    own timing (it decides a few minutes into the hour, once the hour before is published,
    and its command is booked for the whole hour). Under the slot timing model that last print
    is not yet known at the first slot, so hourly rows are, if anything, flattered.
    """
    held: dict[int, Action] = {}

    def decide_slot(view: SlotView, charge_kwh: float) -> Action:
        if view.hour not in held:
            held.clear()
            known = market.billed_cents_per_kwh[: view.hour]
            held[view.hour] = Action(int(decide(known, charge_kwh)))
        return held[view.hour]

    return decide_slot


def hourly_day_ahead_mpc(spec: BatterySpec, market: IntraHourMarket) -> SlotDecideFn:
    """The hourly `day_ahead_mpc` (core/baselines.py), held for each hour."""
    if market.day_ahead is None:
        raise ValueError("day_ahead_mpc needs day-ahead prices")
    return held_hourly(day_ahead_mpc(spec, market.hourly_series(), market.day_ahead), market)


def last_weight(estimate: Estimate | float) -> float:
    """The weight of the newest print in the estimate of each unseen one (the rest goes to the
    hour's day-ahead price): `"last"` = 1, `"last_day_ahead"` = 0.5, or a fitted number."""
    if isinstance(estimate, str):
        if estimate not in ESTIMATE_WEIGHTS:
            raise ValueError(f"unknown estimate {estimate!r}; choose one of {ESTIMATES}")
        return ESTIMATE_WEIGHTS[estimate]
    if not 0.0 <= estimate <= 1.0:
        raise ValueError("the weight of the last print must be in [0, 1]")
    return float(estimate)


def nowcast_hour_mean(view: SlotView, estimate: Estimate | float, day_ahead_price: float) -> float:
    """The billed mean of the view's hour: known prints + the estimate for each unseen one."""
    known = view.known_prints(view.hour)
    seen = known[np.isfinite(known)]
    last = view.last_known_print()
    weight = last_weight(estimate)
    guess = last
    if weight < 1.0 and np.isfinite(day_ahead_price):
        guess = weight * last + (1.0 - weight) * day_ahead_price
    return float((seen.sum() + guess * (PRINTS_PER_HOUR - seen.size)) / PRINTS_PER_HOUR)


class NowcastPlanner:
    """The step DP of one hour: the rest of the hour at the nowcast, then the day-ahead run."""

    def __init__(
        self, spec: BatterySpec, carry: Sequence[float], cadence: Cadence = FIVE_MINUTES
    ) -> None:
        self.cadence = cadence
        self.planner = SlotBattery(spec, cadence).planner()
        self.carry = np.asarray(carry, dtype=np.float64)
        self._key: tuple[int, bytes] | None = None
        self._ahead = np.empty(0)
        self._tail_value: NDArray[np.float64] | None = None

    def _prepare(self, market: IntraHourMarket, hour: int) -> None:
        """Day-ahead run of the later hours, and the value of the part no carry touches.

        Cached by the hour's start and its published day-ahead window, not by the market
        object: the daemon builds a fresh live market every slot, and its twelve slots of an
        hour share one plan of the later hours. The tail's value is cached with its own first
        price as the price before it; the holding term of its first step (start level × price
        change) is added at each use.
        """
        window = market.day_ahead_at(hour, WINDOW_HOURS)
        run = known_day_ahead_run(window) if window is not None else np.empty(0)
        key = (market.hour_start_utc(hour), run.tobytes())
        if key == self._key:
            return
        self._key, self._day_ahead_now = key, float(run[0]) if run.size else float("nan")
        self._ahead = run[1:]
        tail = self._ahead[self.carry.size :]
        tail_prices = slot_prices(tail, self.cadence)
        self._tail_value = self.planner.values(float(tail[0]), tail_prices) if tail.size else None

    def q_values(
        self, view: SlotView, charge_kwh: float, estimate: Estimate | float
    ) -> NDArray[np.float64]:
        """Planned value of each action for this slot from `charge_kwh`."""
        return np.asarray(self.q_table(view, estimate)[self.planner.state_of(charge_kwh)])

    def q_table(self, view: SlotView, estimate: Estimate | float) -> NDArray[np.float64]:
        """Planned value of each (level, action) for this slot."""
        self._prepare(view.market, view.hour)
        now = nowcast_hour_mean(view, estimate, self._day_ahead_now)
        head = self._ahead[: self.carry.size].copy()
        if head.size and np.isfinite(self._day_ahead_now):
            head += self.carry[: head.size] * (now - self._day_ahead_now)
        terminal = None
        if self._tail_value is not None:
            first_tail = self._ahead[self.carry.size]
            before_tail = head[-1] if head.size else now
            terminal = self._tail_value + self.planner.levels_kwh * (first_tail - before_tail)
        steps_left = (PRINTS_PER_HOUR - view.slot) // self.cadence.prints_per_step
        rest = np.concatenate([np.full(steps_left, now), slot_prices(head, self.cadence)])
        return self.planner.q_table(now, rest, terminal)


def nowcast_mpc(
    spec: BatterySpec,
    estimate: Estimate | float = "last_day_ahead",
    carry: Sequence[float] = (),
    cadence: Cadence = FIVE_MINUTES,
) -> SlotDecideFn:
    """Re-plan every step on the nowcast of this hour and the day-ahead prices of later ones."""
    last_weight(estimate)  # a bad estimate fails here, not at the first slot
    nowcaster = NowcastPlanner(spec, carry, cadence)

    def decide(view: SlotView, charge_kwh: float) -> Action:
        return Action(int(np.argmax(nowcaster.q_values(view, charge_kwh, estimate))))

    return decide
