"""Planners for the battery behind the meter: perfect foresight, and the day-ahead planner.

Both run the exact home DP (home_optimum.py), so they respect the owner's rules in planning as
the battery does in acting.

- `home_perfect_foresight` knows every price and every step's net load; with `bill_only` the
  energy left in the battery at the end is worth nothing, so it bounds the *bill* savings any
  rule can reach over the run (the savings table's 100 %).
- `DayAheadHomePlanner` is the causal baseline: it plans the day-ahead prices published by
  each decision (to the end of today, or of tomorrow from 17:00 Chicago: day_ahead.py) and a
  forecast of the home's net load — each future step as the mean of the same step on the
  (up to) seven days before, among the steps already metered — and acts on the plan's first
  step. It re-solves only when the published horizon moves (once a day) and otherwise acts on
  the stored plan (the plan's tail is the optimal plan from any later step of the same
  forecast, so this is what re-solving every step on it would give).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.cadence import Cadence
from controller.core.day_ahead import (
    WINDOW_HOURS,
    day_ahead_window,
    publication_anchor_utc,
    published_until_utc,
)
from controller.core.forecasts import known_day_ahead_run
from controller.core.home import HomeBattery
from controller.core.home_optimum import HomePlanner
from controller.core.home_rollout import HomeMarket
from controller.core.optimum import OptimumResult
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import HOUR_S

__all__ = [
    "FORECAST_DAYS",
    "AnchoredLoad",
    "DayAheadHomePlanner",
    "anchored_load",
    "home_perfect_foresight",
    "net_load_forecast",
]

FORECAST_DAYS = 7


def home_perfect_foresight(
    battery: HomeBattery, market: HomeMarket, bill_only: bool = False
) -> OptimumResult:
    """The exact optimum over the market's steps (see the module docstring for `bill_only`)."""
    planner = HomePlanner(battery)
    terminal = None
    if bill_only:
        terminal = -planner.levels_kwh * float(market.billed_cents_per_kwh[-1])
    return planner.solve(
        market.previous_price_cents_per_kwh, market.billed_cents_per_kwh, market.net_kwh, terminal
    )


def net_load_forecast(
    known_net_kwh: NDArray[np.float64], horizon: int, steps_per_day: int
) -> NDArray[np.float64]:
    """Net load of the `horizon` steps after `known_net_kwh`: each the mean of the same step
    on the up to seven days before that are known (none known: the mean of all; nothing: 0)."""
    n = len(known_net_kwh)
    fallback = float(known_net_kwh.mean()) if n else 0.0
    forecast = np.full(horizon, fallback)
    for k in range(horizon):
        lags = [n + k - d * steps_per_day for d in range(1, FORECAST_DAYS + 1)]
        known = [lag for lag in lags if 0 <= lag < n]
        if known:
            forecast[k] = float(known_net_kwh[known].mean())
    return forecast


@dataclass(frozen=True)
class AnchoredLoad:
    """What a plan for a published day-ahead run knows of the home: the net load metered before
    the run's anchor (day_ahead.publication_anchor_utc). A plan made on it is the same whenever
    it is made, so a daemon restarted mid-day plans what the offline rollout planned."""

    anchor_utc: int
    before_kwh: NDArray[np.float64]
    steps_per_hour: int

    @property
    def key(self) -> tuple[int, int]:
        """What the forecast depends on: the anchor, and how many steps of the week before it
        were metered."""
        week = FORECAST_DAYS * 24 * self.steps_per_hour
        return (self.anchor_utc, min(len(self.before_kwh), week))

    def forecast(self, hours: int) -> NDArray[np.float64]:
        """The net load forecast of every step of the `hours` hours from the anchor (a step's
        value does not depend on how many hours are asked for)."""
        per_hour = self.steps_per_hour
        return net_load_forecast(self.before_kwh, hours * per_hour, 24 * per_hour)


def anchored_load(
    hour_utc: int, step_utc: int, known_net_kwh: NDArray[np.float64], cadence: Cadence
) -> AnchoredLoad:
    """The anchored load of the step at `step_utc` in the hour at `hour_utc`, from the net
    load of every step before it (`known_net_kwh`, oldest first)."""
    anchor = publication_anchor_utc(hour_utc)
    since_anchor = (step_utc - anchor) // cadence.step_s
    before = known_net_kwh[: max(0, len(known_net_kwh) - since_anchor)]
    return AnchoredLoad(anchor, before, cadence.steps_per_hour)


class DayAheadHomePlanner:
    """The causal day-ahead baseline as a step rule (`home_rollout`'s `decide`)."""

    def __init__(
        self,
        battery: HomeBattery,
        market: HomeMarket,
        day_ahead: HourlyPriceSeries,
        history_net_kwh: NDArray[np.float64] | None = None,
    ) -> None:
        self.planner = HomePlanner(battery)
        self.market = market
        self.day_ahead = day_ahead
        self.history = np.zeros(0) if history_net_kwh is None else history_net_kwh
        self.steps_per_hour = market.cadence.steps_per_hour
        self._plan_start = -1
        self._plan_until_utc = -1
        self._plan_q: list[NDArray[np.float64]] = []
        self.solves = 0

    def __call__(self, step: int, charge_kwh: float) -> Action:
        """The action of step `step` from `charge_kwh`."""
        hour_utc = self._hour_utc(step)
        until = published_until_utc(hour_utc)
        if until != self._plan_until_utc or step - self._plan_start >= len(self._plan_q):
            self._replan(step, hour_utc, until)
        offset = step - self._plan_start
        if offset >= len(self._plan_q):
            return Action.IDLE  # no published price for this hour: never guess
        level = self.planner.battery.units_of(charge_kwh)
        return Action(int(np.argmax(self._plan_q[offset][level])))

    def _hour_utc(self, step: int) -> int:
        start = self.market.step_start_utc(step)
        return start - start % HOUR_S

    def _replan(self, step: int, hour_utc: int, until_utc: int) -> None:
        self._plan_start, self._plan_until_utc = step, until_utc
        run = known_day_ahead_run(day_ahead_window(self.day_ahead, hour_utc, WINDOW_HOURS))
        position = step % self.steps_per_hour
        prices = np.repeat(run, self.steps_per_hour)[position:]
        if prices.size == 0:
            self._plan_q = []
            return
        known = np.concatenate([self.history, self.market.net_kwh[:step]])
        nets = net_load_forecast(known, len(prices), 24 * self.steps_per_hour)
        # the holding term of the first step is the same for every action, so any price
        # serves as the one before it; the plan's own first price keeps the plan causal
        before = float(prices[0])
        table: list[NDArray[np.float64]] = [np.zeros(0)] * len(prices)

        def keep(t: int, q: NDArray[np.float64]) -> None:
            table[t] = q

        self.planner.backward(before, prices, nets, None, keep)
        self._plan_q = table
        self.solves += 1
