"""Deciding inside the hour: a market of 5-minute prints, what a slot's decision may see, and
rolling a slot policy over it with hourly billing.

Billing. ComEd bills each hour at the mean of its 5-minute prints, so every kWh moved anywhere
in hour h costs (or earns) that hour's mean `billed_cents_per_kwh[h]`, whichever slot moved it.
Profit is marked to market as in the hourly MDP (accounting.py): cash at each hour's mean plus
the energy stored at the end valued at the last hour's mean, minus the start's stored value.
So hourly perfect foresight (`slot_perfect_foresight`, the exact DP over the slot battery's
levels with each slot priced at its hour's mean) is the upper bound of every intra-hour policy.

Causality. A slot decision sees a `SlotView`: the prints known at its decision time
(`SlotTiming`: the publication delay and the decision delay), the hourly means of the hours
before (the last one from the prints known so far, which is why it is part of the view and not
the market) and the day-ahead prices published by then. The same view is built live from the
price store, so offline and live decisions see the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import step_cash_cents
from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.cadence import FIVE_MINUTES, PRINTS_PER_HOUR, Cadence
from controller.core.day_ahead import day_ahead_window
from controller.core.optimum import OptimumResult
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.slots import DEFAULT_TIMING, SlotBattery, SlotTiming
from controller.core.timestamps import HOUR_S

__all__ = [
    "IntraHourMarket",
    "SlotDecideFn",
    "SlotRolloutResult",
    "SlotView",
    "slot_perfect_foresight",
    "slot_prices",
    "slot_rollout",
]


@dataclass(frozen=True)
class IntraHourMarket:
    """Hours of 5-minute prints (rows of 12, NaN = missing) with their billed hourly means."""

    start_utc: int
    prints_cents_per_kwh: NDArray[np.float64]
    """Shape (hours, 12): slot k of hour h is the print of the interval ending H+5(k+1) min."""
    billed_cents_per_kwh: NDArray[np.float64]
    """Each hour's mean of the prints it has (what ComEd bills)."""
    day_ahead: HourlyPriceSeries | None = None
    name: str = ""

    @classmethod
    def from_prints(
        cls, prints: PrintSeries, day_ahead: HourlyPriceSeries | None = None, name: str = ""
    ) -> IntraHourMarket:
        """The whole hours of a 5-minute series; every hour needs at least one print."""
        whole = prints.whole_hours()
        hourly = whole.hourly()
        hourly.require_no_gaps()
        grid = whole.hour_grid(hourly.start_utc, len(hourly))
        return cls(
            hourly.start_utc, grid, hourly.prices_cents_per_kwh, day_ahead, name or prints.name
        )

    @classmethod
    def over_day_ahead(
        cls, prints: PrintSeries, day_ahead: HourlyPriceSeries, history_hours: int = 48
    ) -> IntraHourMarket:
        """The prints cut to the day-ahead file's hours, plus `history_hours` before them.

        Profiles that plan on day-ahead prices can decide only hours the file covers; a longer
        5-minute file is cut rather than failing at the first uncovered hour.
        """
        whole = prints.whole_hours()
        first_print_hour = whole.first_end_utc - 300
        start = max(first_print_hour, day_ahead.start_utc - history_hours * HOUR_S)
        end = min(whole.interval_end_utc(len(whole) - 1), day_ahead.end_utc)
        if end - start <= history_hours * HOUR_S:
            raise ValueError(
                f"{prints.source or 'the 5-minute prices'} and {day_ahead.source or 'the '}"
                f"day-ahead prices overlap by less than {history_hours} hours of history plus "
                "one decided hour; give files that cover the same days"
            )
        return cls.from_prints(prints.hours_between(start, end), day_ahead)

    @classmethod
    def from_hourly(
        cls, prices: HourlyPriceSeries, day_ahead: HourlyPriceSeries | None = None
    ) -> IntraHourMarket:
        """Hourly prices as hours of twelve equal prints: all an hourly file says of an hour
        is its billed mean, so an agent that decides whole hours on the slot machinery (the
        hourly home agent, profile `da-home`) sees each hour's prints as that mean."""
        prices.require_no_gaps()
        hourly = prices.prices_cents_per_kwh
        flat = np.repeat(hourly[:, None], PRINTS_PER_HOUR, axis=1)
        return cls(prices.start_utc, flat, hourly.copy(), day_ahead, prices.name)

    @property
    def hours(self) -> int:
        """Number of hours."""
        return int(self.billed_cents_per_kwh.shape[0])

    def hour_start_utc(self, hour: int) -> int:
        """UTC start of hour index `hour`."""
        return self.start_utc + hour * HOUR_S

    def hourly_series(self) -> HourlyPriceSeries:
        """The billed means as an hourly series (what the hourly agents trade)."""
        return HourlyPriceSeries(self.start_utc, self.billed_cents_per_kwh, name=self.name)

    def day_ahead_at(self, hour: int, hours: int) -> NDArray[np.float64] | None:
        """Day-ahead prices of hours h … h+hours-1 as published when hour h starts."""
        if self.day_ahead is None:
            return None
        return day_ahead_window(self.day_ahead, self.hour_start_utc(hour), hours)


@dataclass(frozen=True)
class SlotView:
    """What the decision of the step at print position `slot` of hour `hour` knows (see the
    module docstring; a 5-minute slot's position is its index, a 15-minute step's 0, 3, 6, 9)."""

    market: IntraHourMarket
    hour: int
    slot: int
    latency_prints: int

    def known_prints(self, hour: int) -> NDArray[np.float64]:
        """The 12 prints of `hour` (≤ this hour) as known now; NaN = not known (or missing)."""
        row: NDArray[np.float64] = self.market.prints_cents_per_kwh[hour].copy()
        known_slots = (self.hour - hour) * PRINTS_PER_HOUR + self.slot - self.latency_prints
        row[max(0, known_slots) :] = np.nan
        return row

    def hourly_history(self, n_hours: int) -> NDArray[np.float64]:
        """Means of the `n_hours` hours before this one; the last from its prints known now
        (none known yet: the newest known print stands in, never the billed mean, which
        averages prints not published yet)."""
        if not 1 <= n_hours <= self.hour:
            raise ValueError(f"hour {self.hour} has no {n_hours} hours of history before it")
        first = self.hour - n_hours
        history = self.market.billed_cents_per_kwh[first : self.hour].copy()
        last = self.known_prints(self.hour - 1)
        known = np.isfinite(last)
        history[-1] = float(last[known].mean()) if known.any() else self.last_known_print()
        return history

    def prints_stale(self) -> bool:
        """True when the newest print the timing model says is known, and the one before it,
        are both missing: the feed is behind, and the decision idles (the `5min` cadence's
        `stale_prices` guardrail). One missing print is a gap ComEd leaves, not staleness.

        Decided on the view, not on what the feed happened to deliver, so the offline
        rollout and the daemon idle on exactly the same slots.
        """
        newest = self.hour * PRINTS_PER_HOUR + self.slot - self.latency_prints - 1
        flat = self.market.prints_cents_per_kwh.ravel()
        recent = flat[max(0, newest - 1) : newest + 1]
        return not np.isfinite(recent).any()

    def last_known_print(self) -> float:
        """The newest known print (of this hour or the one before; else the mean of the hour
        before those, whose prints have all been published)."""
        for hour in (self.hour, self.hour - 1):
            row = self.known_prints(hour)
            known = np.flatnonzero(np.isfinite(row))
            if known.size:
                return float(row[known[-1]])
        return float(self.market.billed_cents_per_kwh[self.hour - 2])


SlotDecideFn = Callable[[SlotView, float], Action | int]
"""decide(view, charge_kwh) -> the action of the slot the view is for."""


@dataclass(frozen=True)
class SlotRolloutResult:
    """Step-by-step record of one policy over hours [first_hour, first_hour + n) of a market."""

    first_hour: int
    actions: NDArray[np.int64]
    """Shape (hours, steps per hour): 12 for 5-minute slots, 4 for 15-minute steps."""
    charge_before_kwh: NDArray[np.float64]
    grid_kwh: NDArray[np.float64]
    cash_cents: NDArray[np.float64]
    final_charge_kwh: float
    final_price_cents_per_kwh: float
    initial_value_cents: float

    @property
    def profit_cents(self) -> float:
        """Cash at the billed means + final stored value − initial stored value."""
        stored = self.final_charge_kwh * self.final_price_cents_per_kwh
        return float(self.cash_cents.sum()) + stored - self.initial_value_cents

    @property
    def profit_usd(self) -> float:
        """The reported profit in dollars."""
        return self.profit_cents / 100.0


def slot_rollout(
    market: IntraHourMarket,
    spec: BatterySpec,
    decide: SlotDecideFn,
    first_hour: int = 48,
    last_hour: int | None = None,
    timing: SlotTiming = DEFAULT_TIMING,
    cadence: Cadence = FIVE_MINUTES,
) -> SlotRolloutResult:
    """Run `decide` step by step over hours [first_hour, last_hour); hourly billing."""
    end = market.hours if last_hour is None else last_hour
    if not 2 <= first_hour < end <= market.hours:
        raise ValueError(f"need 2 <= first_hour < last_hour <= {market.hours}")
    slot_battery = SlotBattery(spec, cadence)
    shape = (end - first_hour, cadence.steps_per_hour)
    actions = np.zeros(shape, dtype=np.int64)
    charges, grids, cash = np.zeros(shape), np.zeros(shape), np.zeros(shape)
    charge = spec.initial_charge_kwh
    latency = timing.latency_prints
    for offset in range(shape[0]):
        hour = first_hour + offset
        price = float(market.billed_cents_per_kwh[hour])
        for slot, position in enumerate(cadence.print_positions()):
            action = Action(int(decide(SlotView(market, hour, position, latency), charge)))
            result = slot_battery.step(charge, action)
            actions[offset, slot], charges[offset, slot] = int(action), charge
            grids[offset, slot] = result.grid_kwh
            cash[offset, slot] = step_cash_cents(spec, result, price)  # billed at the hour's mean
            charge = result.charge_kwh
    return SlotRolloutResult(
        first_hour,
        actions,
        charges,
        grids,
        cash,
        charge,
        float(market.billed_cents_per_kwh[end - 1]),
        spec.initial_charge_kwh * float(market.billed_cents_per_kwh[first_hour - 1]),
    )


def slot_prices(
    billed_cents_per_kwh: NDArray[np.float64], cadence: Cadence = FIVE_MINUTES
) -> NDArray[np.float64]:
    """Each hour's price repeated for its steps (what every step of the hour is billed)."""
    return np.repeat(billed_cents_per_kwh, cadence.steps_per_hour)


def slot_perfect_foresight(
    market: IntraHourMarket,
    spec: BatterySpec,
    first_hour: int = 48,
    last_hour: int | None = None,
    cadence: Cadence = FIVE_MINUTES,
) -> OptimumResult:
    """Hourly perfect foresight on the step battery: the exact bound of control at this
    cadence (at the hourly cadence, the hourly optimum)."""
    end = market.hours if last_hour is None else last_hour
    billed = market.billed_cents_per_kwh
    planner = SlotBattery(spec, cadence).planner()
    prices = slot_prices(billed[first_hour:end], cadence)
    return planner.solve(float(billed[first_hour - 1]), prices)
