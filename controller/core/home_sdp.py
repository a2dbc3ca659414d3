"""`sdp_mpc` behind the meter: the stochastic DP of sdp.py on the home battery's moves.

Why: the arbitrage `sdp_mpc` pays a discharge 5/12 kWh at the hour's expected price whatever the
home uses, so with export off it would hold charge back for a spike the home cannot absorb.
This planner runs the same backward induction over (level, e, σ) and the same expectation over
the next print, but each slot's (level, action) moves are the home DP's (home_optimum.py) for
that slot's forecast net load, and a move's cash is what it changes on the meter at the
hour's expected price. The forecast is the one the home `nowcast_mpc` plans on
(home_planners.AnchoredLoad: the week metered before the run's anchor), so both planners know
the same of the home, and a daemon restarted mid-day makes the plan the offline rollout made.

With export "full", grid charging and no load, every move is the arbitrage battery's, and the
values at the arbitrage planner's levels are the arbitrage `sdp_mpc`'s (a test).

Cost: the home battery's 1/120 kWh grid has 1,621 levels for the paper battery (the arbitrage
slot grid has 66), so a solve keeps about 3.5 MB per slot, 1.3 GB over the longest run (31
hours), and takes seconds; it is made again when the run or the anchored load changes (at the
anchor: midnight and 17:00 Chicago). The 5-minute cadence only, as sdp.py.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.cadence import PRINT_S, PRINTS_PER_HOUR
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.deviation_model import DeviationModel
from controller.core.forecasts import known_day_ahead_run
from controller.core.home import HomeBattery
from controller.core.home_nowcast import step_inputs
from controller.core.home_optimum import HomePlanner
from controller.core.home_planners import AnchoredLoad, anchored_load
from controller.core.home_rollout import HomeMarket
from controller.core.intra_hour import IntraHourMarket, SlotView
from controller.core.sdp import SdpPlanner, SdpSolve, SlotMoves
from controller.core.slots import DEFAULT_TIMING, SlotTiming

__all__ = ["HomeSdpPlanner", "HomeSdpRule"]

_FORECAST_HOURS = 2 * WINDOW_HOURS
"""Hours of forecast kept from the anchor: more than any run reaches (its end is at most 31
hours after 17:00)."""


class HomeSdpPlanner(SdpPlanner):
    """The stochastic DP of one home battery on one deviation model (see the module
    docstring)."""

    def __init__(
        self, battery: HomeBattery, model: DeviationModel, latency_prints: int = 1
    ) -> None:
        if battery.cadence.steps_per_hour != PRINTS_PER_HOUR:
            raise ValueError(
                "sdp_mpc decides every 5-minute print: give the home battery the 5min cadence"
            )
        super().__init__(battery.spec, model, latency_prints)
        self.battery = battery
        self.home = HomePlanner(battery)
        self.levels_kwh = self.home.levels_kwh
        self._load: AnchoredLoad | None = None
        self._forecast_kwh = np.zeros(0)

    def q_rows(
        self,
        view: SlotView,
        known_net_kwh: NDArray[np.float64],
        levels: int | NDArray[np.int64] | None = None,
    ) -> NDArray[np.float64] | None:
        """Q of each action at the given levels (default: every level) of the view's slot, or
        None when the slot's hour has no published day-ahead price (never guess one).

        `known_net_kwh`: the net load of every slot before this one, oldest first (the week
        before the run's anchor is what the forecast reads)."""
        window = view.market.day_ahead_at(view.hour, WINDOW_HOURS)
        if window is None or known_day_ahead_run(window).size == 0:
            return None
        hour_utc = view.market.hour_start_utc(view.hour)
        load = anchored_load(
            hour_utc, hour_utc + view.slot * PRINT_S, known_net_kwh, self.battery.cadence
        )
        if self._load is None or load.key != self._load.key:
            self._load = load
            self._forecast_kwh = load.forecast(_FORECAST_HOURS)
            self._cache = None  # planned on another forecast
        return self._q(view, slice(None) if levels is None else levels)

    def q_values(self, view: SlotView, charge_kwh: float) -> NDArray[np.float64]:
        """Refused: a home plan needs the metered load (`q_rows`)."""
        raise TypeError("the home sdp_mpc plans on the metered load: call q_rows")

    def q_table(
        self, view: SlotView, levels: NDArray[np.int64] | None = None
    ) -> NDArray[np.float64]:
        """Refused: a home plan needs the metered load (`q_rows`)."""
        raise TypeError("the home sdp_mpc plans on the metered load: call q_rows")

    def _slot_nets(self, start_slot_utc: int, n_slots: int) -> tuple[float, ...]:
        """The forecast net load of each slot of a solve from `start_slot_utc`."""
        assert self._load is not None, "q_rows sets the anchored load before any solve"
        first = (start_slot_utc - self._load.anchor_utc) // PRINT_S
        if first + n_slots > len(self._forecast_kwh):
            raise ValueError("the day-ahead run reaches past the forecast's hours")
        return tuple(float(x) for x in self._forecast_kwh[first : first + n_slots])

    def _moves_at(self, solve: SdpSolve, t: int) -> SlotMoves:
        """The home DP's moves for slot t's forecast net load (cached per value)."""
        tables = self.home.tables(solve.nets_kwh[t])
        return SlotMoves(tables.next_state, tables.meter_change_kwh, tables.cycle_cents)

    def _level_of(self, charge_kwh: float) -> int:
        """The home grid's unit level of a charge."""
        return self.battery.units_of(charge_kwh)


class HomeSdpRule:
    """The planner as a step rule (`StepDecideFn`) on a home market cut from `prints` (the
    same inputs as home_nowcast.HomeNowcastRule)."""

    def __init__(
        self,
        battery: HomeBattery,
        prints: IntraHourMarket,
        home: HomeMarket,
        first_hour: int,
        model: DeviationModel,
        timing: SlotTiming = DEFAULT_TIMING,
        history_net_kwh: NDArray[np.float64] | None = None,
    ) -> None:
        self.battery = battery
        self.planner = HomeSdpPlanner(battery, model, timing.latency_prints)
        history = np.zeros(0) if history_net_kwh is None else history_net_kwh
        self.inputs = step_inputs(prints, home, first_hour, history, timing)

    def __call__(self, step: int, charge_kwh: float) -> Action:
        """The action of step `step` from `charge_kwh`."""
        view, known = self.inputs(step)
        q = self.planner.q_rows(view, known, self.battery.units_of(charge_kwh))
        return Action.IDLE if q is None else Action(int(np.argmax(q)))
