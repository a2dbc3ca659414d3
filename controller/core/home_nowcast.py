"""`nowcast_mpc` behind the meter: the 5-minute planner that respects the owner's rules.

The arbitrage `nowcast_mpc` (nowcast.py) re-plans every step: the rest of the hour at a
nowcast of its billed mean (the prints known so far, each unseen one estimated from the newest
print and the hour's day-ahead price), the later hours at their published day-ahead prices.
This one plans the same prices with the exact home DP (home_optimum.py) and a forecast of the
home's net load (home_planners.net_load_forecast), so its plan knows that a discharge is worth
at most the net load when the battery may not export. Its Q-table is also the plan hint of the
`da5-home` observation.

Cost, and why the plan is the same live and offline. The later hours are planned once per
published run, from the run's *anchor* (day_ahead.publication_anchor_utc: today's midnight, or
17:00 once tomorrow's prices are out) on the load metered before the anchor: one backward pass
gives the value of every level at every later hour boundary. Each step then plans only the
rest of its own hour (≤ 12 steps) at the nowcast and adds that value at the boundary. Because
the anchor and what was known before it do not depend on when the plan is made, a daemon
restarted mid-day makes the plan the offline rollout made.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.cadence import PRINTS_PER_HOUR
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.forecasts import known_day_ahead_run
from controller.core.home import HomeBattery
from controller.core.home_optimum import HomePlanner
from controller.core.home_planners import anchored_load
from controller.core.home_rollout import HomeMarket
from controller.core.intra_hour import IntraHourMarket, SlotView
from controller.core.nowcast import Estimate, nowcast_hour_mean
from controller.core.slots import DEFAULT_TIMING, SlotTiming
from controller.core.timestamps import HOUR_S

__all__ = ["HomeNowcastPlanner", "HomeNowcastRule", "slot_view_at", "step_inputs"]


class HomeNowcastPlanner:
    """The home `nowcast_mpc`'s Q-table of a slot, from its view and the metered net load."""

    def __init__(self, battery: HomeBattery, estimate: Estimate | float = "last_day_ahead") -> None:
        self.planner = HomePlanner(battery)
        self.cadence = battery.cadence
        self.estimate = estimate
        self._plan_hour_utc = -1
        self._key: tuple[int, int] | None = None
        self._run = np.zeros(0)
        self._forecast = np.zeros(0)
        self._boundary: list[NDArray[np.float64]] = []
        self.solves = 0

    def q_table(
        self, view: SlotView, known_net_kwh: NDArray[np.float64]
    ) -> NDArray[np.float64] | None:
        """The planned value of every (level, action) of the view's step, or None when the
        step's hour has no published day-ahead price (never guess one).

        `known_net_kwh`: the net load of the steps before this one, oldest first — at least the
        seven days before the run's anchor for the forecast to see them all.
        """
        per_hour = self.cadence.steps_per_hour
        position = view.slot // self.cadence.prints_per_step
        step_utc = view.market.hour_start_utc(view.hour) + position * self.cadence.step_s
        self._prepare(view, step_utc, known_net_kwh)
        k = (view.market.hour_start_utc(view.hour) - self._plan_hour_utc) // HOUR_S
        if not 0 <= k < len(self._run):
            return None
        now = nowcast_hour_mean(view, self.estimate, float(self._run[k]))
        steps_left = per_hour - position
        first = k * per_hour + position
        nets = self._forecast[first : first + steps_left]
        terminal = None
        if k + 1 < len(self._run):
            first_tail = float(self._run[k + 1])
            terminal = self._boundary[k + 1] + self.planner.levels_kwh * (first_tail - now)
        q, _ = self.planner.backward(now, np.full(steps_left, now), nets, terminal)
        return q

    def _prepare(self, view: SlotView, step_utc: int, known_net_kwh: NDArray[np.float64]) -> None:
        """The plan of the later hours, made once per what it plans on: the anchor, the days of
        metered load before it the forecast reads, and the run as published (a run still
        missing at the first step is planned when it arrives). A plan made at an earlier hour
        serves while the run it knows is the published run from this hour on; else it is made
        from this hour, on the anchor's forecast: the values at the later boundaries depend on
        nothing before them, so it is the plan from the anchor, which the day-ahead prices of
        the hours already past (which a live daemon no longer reads) would not change."""
        hour_utc = view.market.hour_start_utc(view.hour)
        load = anchored_load(hour_utc, step_utc, known_net_kwh, self.cadence)
        window = view.market.day_ahead_at(view.hour, WINDOW_HOURS)
        run = known_day_ahead_run(window) if window is not None else np.zeros(0)
        per_hour = self.cadence.steps_per_hour
        k = (hour_utc - self._plan_hour_utc) // HOUR_S
        if load.key == self._key and k >= 0 and np.array_equal(self._run[k:], run):
            return
        hours_in = (hour_utc - load.anchor_utc) // HOUR_S
        forecast = load.forecast(hours_in + len(run))
        self._key, self._run, self._plan_hour_utc = load.key, run, hour_utc
        self._forecast = forecast[hours_in * per_hour :]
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


class HomeNowcastRule:
    """The planner as a step rule (`StepDecideFn`) on a home market cut from `prints`: step t
    of `home` is a step of hour `first_hour + t // steps_per_hour`; `history_net_kwh` is the
    metered net load before the market's first step."""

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
        self.battery = battery
        self.planner = HomeNowcastPlanner(battery, estimate)
        history = np.zeros(0) if history_net_kwh is None else history_net_kwh
        self.inputs = step_inputs(prints, home, first_hour, history, timing)

    def __call__(self, step: int, charge_kwh: float) -> Action:
        """The action of step `step` from `charge_kwh`."""
        q = self.planner.q_table(*self.inputs(step))
        if q is None:
            return Action.IDLE
        return Action(int(np.argmax(q[self.battery.units_of(charge_kwh)])))


def step_inputs(
    prints: IntraHourMarket,
    home: HomeMarket,
    first_hour: int,
    history_net_kwh: NDArray[np.float64],
    timing: SlotTiming = DEFAULT_TIMING,
) -> Callable[[int], tuple[SlotView, NDArray[np.float64]]]:
    """What step t of `home` (cut from hour `first_hour` of `prints`) knows: its view, and the
    metered net load of every step before it (`history_net_kwh`, then the market's own)."""
    view = slot_view_at(prints, first_hour, home.cadence.steps_per_hour, timing)
    net = np.concatenate([history_net_kwh, home.net_kwh])

    def inputs(step: int) -> tuple[SlotView, NDArray[np.float64]]:
        return view(step), net[: len(history_net_kwh) + step]

    return inputs


def slot_view_at(
    prints: IntraHourMarket, first_hour: int, steps_per_hour: int, timing: SlotTiming
) -> Callable[[int], SlotView]:
    """The view of step t of a home market that starts at `first_hour` of `prints`."""
    prints_per_step = PRINTS_PER_HOUR // steps_per_hour

    def view(step: int) -> SlotView:
        offset, position = divmod(step, steps_per_hour)
        return SlotView(
            prints, first_hour + offset, position * prints_per_step, timing.latency_prints
        )

    return view
