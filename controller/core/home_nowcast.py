"""`nowcast_mpc` behind the meter: the 5-minute planner that respects the owner's rules.

The arbitrage `nowcast_mpc` (nowcast.py) re-plans every step: the rest of the hour at a
nowcast of its billed mean (the prints known so far, each unseen one estimated from the newest
print and the hour's day-ahead price), the later hours at their published day-ahead prices.
This one plans the same prices with the exact home DP (home_optimum.py) and a forecast of the
home's net load (home_planners.net_load_forecast), so its plan knows that a discharge is worth
at most the net load when the battery may not export.

Cost. One backward pass over the whole published run whenever the run moves (once a day)
gives the value of every level at every later hour boundary; each step then plans only the
rest of its own hour (≤ 12 steps) at the nowcast and adds that value at the boundary: the same
plan as a backward pass over everything, at a twelfth of the cost per step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.day_ahead import WINDOW_HOURS, published_until_utc
from controller.core.forecasts import known_day_ahead_run
from controller.core.home import HomeBattery
from controller.core.home_optimum import HomePlanner
from controller.core.home_planners import net_load_forecast
from controller.core.home_rollout import HomeMarket
from controller.core.intra_hour import IntraHourMarket, SlotView
from controller.core.nowcast import Estimate, nowcast_hour_mean
from controller.core.slots import DEFAULT_TIMING, SlotTiming

__all__ = ["HomeNowcastPlanner"]


class HomeNowcastPlanner:
    """The home `nowcast_mpc` as a step rule on a home market cut from an intra-hour market
    (step t of `home` is a step of hour `first_hour + t // steps_per_hour` of `prints`)."""

    def __init__(
        self,
        battery: HomeBattery,
        prints: IntraHourMarket,
        home: HomeMarket,
        first_hour: int,
        estimate: Estimate | float = "last_day_ahead",
        timing: SlotTiming = DEFAULT_TIMING,
        history_net_kwh: NDArray[np.float64] | None = None,
    ) -> None:
        self.planner = HomePlanner(battery)
        self.prints, self.home, self.first_hour = prints, home, first_hour
        self.estimate, self.latency = estimate, timing.latency_prints
        self.cadence = home.cadence
        self.history = np.zeros(0) if history_net_kwh is None else history_net_kwh
        self._run_hour = -1
        self._run_until = -1
        self._run_step = 0
        self._run = np.zeros(0)
        self._forecast = np.zeros(0)
        self._boundary: list[NDArray[np.float64]] = []
        self.solves = 0

    def __call__(self, step: int, charge_kwh: float) -> Action:
        """The action of step `step` from `charge_kwh`."""
        q = self.q_table(step)
        if q is None:
            return Action.IDLE  # no published day-ahead price for this hour: never guess
        return Action(int(np.argmax(q[self.planner.battery.units_of(charge_kwh)])))

    def q_table(self, step: int) -> NDArray[np.float64] | None:
        """The planned value of every (level, action) at step `step` (None: nothing known)."""
        per_hour = self.cadence.steps_per_hour
        offset, position = divmod(step, per_hour)
        hour = self.first_hour + offset
        self._prepare(hour, step - position)
        k = hour - self._run_hour
        if k >= len(self._run):
            return None
        view = SlotView(self.prints, hour, position * self.cadence.prints_per_step, self.latency)
        now = nowcast_hour_mean(view, self.estimate, float(self._run[k]))
        steps_left = per_hour - position
        forecast_from = step - self._run_step
        nets = self._forecast[forecast_from : forecast_from + steps_left]
        terminal = None
        if k + 1 < len(self._run):
            first_tail = float(self._run[k + 1])
            terminal = self._boundary[k + 1] + self.planner.levels_kwh * (first_tail - now)
        q, _ = self.planner.backward(now, np.full(steps_left, now), nets, terminal)
        return q

    def _prepare(self, hour: int, hour_step: int) -> None:
        """Solve the published run once it moves (see the module docstring)."""
        hour_utc = self.prints.hour_start_utc(hour)
        until = published_until_utc(hour_utc)
        if until == self._run_until and 0 <= hour - self._run_hour < len(self._run):
            return
        window = self.prints.day_ahead_at(hour, WINDOW_HOURS)
        self._run = known_day_ahead_run(window) if window is not None else np.zeros(0)
        self._run_hour, self._run_until, self._run_step = hour, until, hour_step
        per_hour = self.cadence.steps_per_hour
        known = np.concatenate([self.history, self.home.net_kwh[:hour_step]])
        self._forecast = net_load_forecast(known, len(self._run) * per_hour, 24 * per_hour)
        self._boundary = self._boundary_values(per_hour)
        self.solves += 1

    def _boundary_values(self, per_hour: int) -> list[NDArray[np.float64]]:
        """Value of each level at the start of each hour of the run, its own first price
        taken as the price before it (so a caller adds the holding term of its step)."""
        values: list[NDArray[np.float64]] = [np.zeros(0)] * len(self._run)
        if len(self._run) < 2:
            return values
        prices = np.repeat(self._run, per_hour)
        steps: dict[int, NDArray[np.float64]] = {}

        def keep(t: int, q: NDArray[np.float64]) -> None:
            if t % per_hour == 0:
                steps[t] = q.max(axis=1)

        self.planner.backward(float(prices[0]), prices, self._forecast, None, keep)
        levels = self.planner.levels_kwh
        for k in range(1, len(self._run)):
            before = float(self._run[k - 1])
            values[k] = steps[k * per_hour] - levels * (float(self._run[k]) - before)
        return values
