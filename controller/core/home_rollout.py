"""Rolling a policy over a home's steps: the meter with and without the battery, and the bill.

A `HomeMarket` is the steps of one cadence with the price each step is billed at (its hour's
mean: ComEd's Hourly Pricing) and the home's net load in it. `home_rollout` drives any decision
rule step by step through `HomeBattery.step`, so what a policy may do is what the owner's rules
allow, whatever it asks for. The result keeps both meters, so a step's saving is the bill without
the battery (the idle meter) minus the bill with it, minus the battery's wear (its cycle cost);
summed, savings plus the stored energy's value at the end (minus at the start) is the marked-to-
market profit of the arbitrage accounting (accounting.py), which the optimum maximises.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import DecideFn
from controller.core.actions import Action
from controller.core.cadence import Cadence
from controller.core.home import HomeBattery, idle_meter_kwh
from controller.core.home_energy import NetLoad
from controller.core.intra_hour import SlotDecideFn, SlotView
from controller.core.market import Market
from controller.core.timestamps import CHICAGO, HOUR_S

__all__ = [
    "HomeMarket",
    "HomeRolloutResult",
    "MonthRow",
    "StepDecideFn",
    "home_rollout",
    "hourly_decider",
    "monthly",
    "slot_decider",
]

StepDecideFn = Callable[[int, float], Action | int]
"""decide(step index in the market, charge_kwh) -> that step's action."""


@dataclass(frozen=True)
class HomeMarket:
    """Steps of `cadence` from `start_utc`: each step's billed price and the home's net load."""

    start_utc: int
    cadence: Cadence
    billed_cents_per_kwh: NDArray[np.float64]
    net_kwh: NDArray[np.float64]
    previous_price_cents_per_kwh: float
    """The billed price of the hour before the first step (the first step's holding term)."""

    @classmethod
    def from_hourly(
        cls, market: Market, home: NetLoad, cadence: Cadence, first_hour: int, last_hour: int
    ) -> HomeMarket:
        """Hours [first_hour, last_hour) of an hourly market, each billed at its price."""
        prices = market.prices
        return cls.over_hours(
            prices.prices_cents_per_kwh, prices.start_utc, home, cadence, first_hour, last_hour
        )

    @classmethod
    def over_hours(
        cls,
        billed_cents_per_kwh: NDArray[np.float64],
        start_utc: int,
        home: NetLoad,
        cadence: Cadence,
        first_hour: int,
        last_hour: int,
    ) -> HomeMarket:
        """Hours [first_hour, last_hour) of hourly billed prices that start at `start_utc`
        (an hourly series, or an intra-hour market's billed means)."""
        if not 1 <= first_hour < last_hour <= len(billed_cents_per_kwh):
            raise ValueError(f"need 1 <= first_hour < last_hour <= {len(billed_cents_per_kwh)}")
        first_utc = start_utc + first_hour * HOUR_S
        n_steps = (last_hour - first_hour) * cadence.steps_per_hour
        return cls(
            first_utc,
            cadence,
            np.repeat(billed_cents_per_kwh[first_hour:last_hour], cadence.steps_per_hour),
            home.net_kwh(first_utc, n_steps, cadence.step_s),
            float(billed_cents_per_kwh[first_hour - 1]),
        )

    def __len__(self) -> int:
        return int(self.billed_cents_per_kwh.shape[0])

    def step_start_utc(self, step: int) -> int:
        """UTC start of step `step`."""
        return self.start_utc + step * self.cadence.step_s


@dataclass(frozen=True)
class HomeRolloutResult:
    """Step-by-step record of one policy on a home market."""

    market: HomeMarket
    actions: NDArray[np.int64]
    charge_before_kwh: NDArray[np.float64]
    meter_kwh: NDArray[np.float64]
    idle_meter_kwh: NDArray[np.float64]
    wear_cents: NDArray[np.float64]
    final_charge_kwh: float
    initial_charge_kwh: float

    @property
    def bill_cents(self) -> NDArray[np.float64]:
        """Each step's supply charge with the battery (negative = a credit)."""
        return np.asarray(self.market.billed_cents_per_kwh * self.meter_kwh)

    @property
    def idle_bill_cents(self) -> NDArray[np.float64]:
        """Each step's supply charge without the battery."""
        return np.asarray(self.market.billed_cents_per_kwh * self.idle_meter_kwh)

    @property
    def savings_cents(self) -> NDArray[np.float64]:
        """Each step's bill without the battery − with it − the battery's wear."""
        return self.idle_bill_cents - self.bill_cents - self.wear_cents

    @property
    def total_savings_usd(self) -> float:
        """The whole run's savings in dollars."""
        return float(self.savings_cents.sum()) / 100.0

    @property
    def profit_cents(self) -> float:
        """Savings + the stored energy's value at the last price − its value at the start:
        the arbitrage accounting's profit (what the optimum maximises)."""
        final_price = float(self.market.billed_cents_per_kwh[-1])
        start_price = self.market.previous_price_cents_per_kwh
        stored = self.final_charge_kwh * final_price - self.initial_charge_kwh * start_price
        return float(self.savings_cents.sum()) + stored


def home_rollout(
    battery: HomeBattery,
    market: HomeMarket,
    decide: StepDecideFn,
    charge_kwh: float | None = None,
) -> HomeRolloutResult:
    """Run `decide` over every step of `market` from `charge_kwh` (default: the spec's)."""
    n = len(market)
    actions = np.zeros(n, dtype=np.int64)
    charges, meters, wear = np.zeros(n), np.zeros(n), np.zeros(n)
    idle = idle_meter_kwh(battery.rule, market.net_kwh)
    start = battery.spec.initial_charge_kwh if charge_kwh is None else charge_kwh
    charge = start
    cycle_cents_per_kwh = battery.spec.cycle_cost_cents_per_kwh
    for t in range(n):
        action = Action(int(decide(t, charge)))
        result = battery.step(charge, action, float(market.net_kwh[t]))
        actions[t], charges[t] = int(action), charge
        meters[t] = idle[t] + result.grid_kwh
        wear[t] = cycle_cents_per_kwh * result.discharged_kwh
        charge = result.charge_kwh
    return HomeRolloutResult(market, actions, charges, meters, idle, wear, charge, start)


def hourly_decider(decide: DecideFn, market: Market, first_hour: int) -> StepDecideFn:
    """An hourly policy (`decide(known prices, charge)`) as a step rule on hourly steps."""
    prices = market.prices.prices_cents_per_kwh

    def step_decide(step: int, charge_kwh: float) -> Action | int:
        return decide(prices[: first_hour + step], charge_kwh)

    return step_decide


def slot_decider(
    decide: SlotDecideFn,
    market_view: Callable[[int, int], SlotView],
    first_hour: int,
    cadence: Cadence,
) -> StepDecideFn:
    """A slot policy as a step rule: step t is position t mod steps-per-hour of its hour.

    `market_view(hour, print_position)` builds the slot's view (intra_hour.SlotView).
    """
    positions = list(cadence.print_positions())

    def step_decide(step: int, charge_kwh: float) -> Action | int:
        hour, slot = divmod(step, cadence.steps_per_hour)
        return decide(market_view(first_hour + hour, positions[slot]), charge_kwh)

    return step_decide


@dataclass(frozen=True)
class MonthRow:
    """One Chicago calendar month of a rollout."""

    month: str
    """`YYYY-MM`, Chicago time."""
    bill_without_usd: float
    bill_with_usd: float
    savings_usd: float
    net_load_kwh: float
    """The home's load − PV in the month."""


def monthly(result: HomeRolloutResult) -> list[MonthRow]:
    """The rollout's steps summed by the Chicago month they start in."""
    market = result.market
    months = [_month(market.step_start_utc(t)) for t in range(len(market))]
    rows: list[MonthRow] = []
    keys = sorted(set(months))
    labels = np.array(months)
    for key in keys:
        mask = labels == key
        rows.append(
            MonthRow(
                key,
                float(result.idle_bill_cents[mask].sum()) / 100,
                float((result.bill_cents[mask] + result.wear_cents[mask]).sum()) / 100,
                float(result.savings_cents[mask].sum()) / 100,
                float(market.net_kwh[mask].sum()),
            )
        )
    return rows


def _month(moment_utc: int) -> str:
    return datetime.fromtimestamp(moment_utc, UTC).astimezone(CHICAGO).strftime("%Y-%m")
