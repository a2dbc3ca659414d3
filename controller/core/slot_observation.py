"""The observation of a 5-minute decision (`da5-v1`), built once for trainer, evaluation and daemon.

`da5-v1` is `da-v1`'s hourly part with the hour's price replaced by what a slot knows, plus
what happens inside the hour. All prices are scaled like da-v1's: relative to the median of the
48 hourly means in units of their mean absolute deviation, clipped to ±`SCALED_LIMIT`.

- 48 hourly means, oldest first; the newest from the prints of that hour known now;
- the charge as a fraction of capacity; the hour's Chicago time features; the slot (k / 12);
- the 32 day-ahead prices of hours h … h+31 as published, with a mask;
- the 12 prints of the current hour known at the decision (the median where not), with a mask;
- the 12 newest known prints, across the hour boundary, oldest first (how a spike develops);
- the nowcast's deviation from the hour's day-ahead price (core/nowcast.py, `last_day_ahead`);
- the plan hint: `nowcast_mpc`'s value of each action relative to the best one, in units of
  the scale × one hour at full power, clipped to [-20, 0] — so a network that ignores every
  other feature acts exactly as `nowcast_mpc` (the `plan_hint_q` network starts there).
  `da5-sdp-v1` takes the hint from `sdp_mpc` (core/sdp.py) on the bundle's deviation model
  instead; `da5-model-v1` has no hint at all (a network that must learn the decision itself,
  trained on prints the deviation model simulates).
- `da5-home-v1` (the battery behind the meter, core/home.py) adds, before the hint, what the
  home does: the metered net load (load − PV) of the 12 steps before, and the forecast of the
  next 12 (home_planners.net_load_forecast), each as mean power over the battery's rated power;
  the export rule (one-hot) and whether grid charging is allowed. Its hint is the home
  `nowcast_mpc` (home_nowcast.py), which plans within the owner's rules; `da5-home-sdp-v1`'s
  is the home `sdp_mpc` (home_sdp.py) on the bundle's deviation model.

The view (`SlotView`) decides what is known, so the same row is built offline from a market
and live from the prints the daemon has received.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.cadence import FIVE_MINUTES, PRINTS_PER_HOUR, Cadence
from controller.core.deviation_model import DeviationModel
from controller.core.home import EXPORT_RULES, HOME_UNITS_PER_KWH, HomeBattery, HomeRule
from controller.core.home_nowcast import HomeNowcastPlanner
from controller.core.home_planners import net_load_forecast
from controller.core.home_sdp import HomeSdpPlanner
from controller.core.intra_hour import SlotView
from controller.core.nowcast import Estimate, NowcastPlanner, nowcast_hour_mean
from controller.core.observation import (
    MIN_SCALE_CENTS_PER_KWH,
    SCALED_LIMIT,
    TIME_FEATURES,
    ObservationError,
    plan_hint_rows,
    time_features,
)
from controller.core.sdp import SdpPlanner

__all__ = [
    "DA5_FIT_OBSERVATION",
    "DA5_HOME_OBSERVATION",
    "DA5_HOME_SDP_OBSERVATION",
    "DA5_MODEL_OBSERVATION",
    "DA5_OBSERVATION",
    "DA5_SDP_OBSERVATION",
    "DA15_FIT_OBSERVATION",
    "DA_HOME_OBSERVATION",
    "HISTORY_HOURS",
    "HOME_STEPS",
    "N_HOURLY",
    "SlotObservationBuilder",
    "SlotObservationSpec",
]

N_HOURLY = 48
HISTORY_HOURS = N_HOURLY + 2
"""Hours a live or replayed market keeps before the decided one: the 48-hour window, plus two
whose prints the recent prints may reach into (their means are never read: NaN)."""
DAY_AHEAD_HOURS = 32
RECENT_PRINTS = 12
HintPlanner = Literal["nowcast", "sdp", "home_nowcast", "home_sdp", "none"]
HOME_HINTS = ("home_nowcast", "home_sdp")
"""The hints that plan within the owner's rules: a home row takes one of them."""
HOME_STEPS = 12
"""Steps of metered net load before the decision, and of its forecast after, in a home row."""


@dataclass(frozen=True)
class SlotObservationSpec:
    """Versioned description of a 5-minute observation (see the module docstring)."""

    version: str = "da5-v1"
    hint_estimate: Estimate | float = "last_day_ahead"
    hint_carry: tuple[float, ...] = ()
    """The plan hint's nowcast rule (core/nowcast.py); a new rule needs a new version."""
    hint_planner: HintPlanner = "nowcast"
    """Who plans the hint: `nowcast_mpc`, `sdp_mpc` on the bundle's deviation model, or no
    hint (the row ends with the nowcast feature)."""

    home: bool = False
    """The row describes the home behind the meter (see the module docstring)."""

    def __post_init__(self) -> None:
        if self.home != (self.hint_planner in HOME_HINTS) and self.hint_planner != "none":
            raise ValueError(f"{self.version}: a home row takes a home planner's hint")

    @property
    def needs_deviation_model(self) -> bool:
        """The builder cannot build a row without the bundle's deviation model."""
        return self.hint_planner in ("sdp", "home_sdp")

    @property
    def length(self) -> int:
        """Number of float32 values."""
        return len(self.features())

    def features(self) -> list[str]:
        """Feature names in order, as written to the manifest."""
        names = [f"price_scaled_lag_{lag}" for lag in range(N_HOURLY, 0, -1)]
        names += ["charge_fraction", *TIME_FEATURES, "slot_fraction"]
        names += [f"day_ahead_scaled_hour_{k}" for k in range(DAY_AHEAD_HOURS)]
        names += [f"day_ahead_known_hour_{k}" for k in range(DAY_AHEAD_HOURS)]
        names += [f"print_scaled_slot_{k}" for k in range(PRINTS_PER_HOUR)]
        names += [f"print_known_slot_{k}" for k in range(PRINTS_PER_HOUR)]
        names += [f"recent_print_scaled_{k}" for k in range(RECENT_PRINTS, 0, -1)]
        names += ["nowcast_minus_day_ahead_scaled"]
        if self.home:
            names += [f"net_load_power_lag_{k}" for k in range(HOME_STEPS, 0, -1)]
            names += [f"net_load_forecast_power_{k}" for k in range(HOME_STEPS)]
            names += [f"export_{rule}" for rule in EXPORT_RULES] + ["grid_charging"]
        if self.hint_planner != "none":
            names += [f"plan_hint_{self.hint_planner}_{a.name.lower()}" for a in Action]
        return names

    def as_dict(self) -> dict[str, object]:
        """Manifest form."""
        return {"version": self.version, "length": self.length, "features": self.features()}


DA5_OBSERVATION = SlotObservationSpec()
DA5_FIT_OBSERVATION = SlotObservationSpec(
    version="da5-fit-v1",
    hint_estimate=0.5,
    hint_carry=(0.528, 0.329, 0.275, 0.18, 0.122, 0.134),
)
"""`da5-v1` with the hint on `nowcast_fit`, the rule `benchmarks/intra_hour.py` fits to the
decision on ComEd's prints of Jun 1–20 2024 (the train days): the last print weighs 0.5 against
the hour's day-ahead price, and the hour's deviation from its day-ahead price carries into the
next six hours with these least-squares slopes (rounded to 3 decimals; a test refits them).
The bundled default model's profile, `da5-fit`."""
DA15_FIT_OBSERVATION = SlotObservationSpec(
    version="da15-fit-v1",
    hint_estimate=DA5_FIT_OBSERVATION.hint_estimate,
    hint_carry=DA5_FIT_OBSERVATION.hint_carry,
)
"""`da5-fit-v1`'s features at the 15-minute cadence: the same rows, the plan hint planned in
15-minute steps (so a new version: the hint's numbers differ)."""
DA5_SDP_OBSERVATION = SlotObservationSpec(
    version="da5-sdp-v1", hint_estimate=DA5_FIT_OBSERVATION.hint_estimate, hint_planner="sdp"
)
"""`da5-v1`'s rows with the hint planned by `sdp_mpc` on the bundle's deviation model (the
nowcast feature on `nowcast_fit`'s last-print weight). Profile `da5-sdp`."""
DA5_MODEL_OBSERVATION = SlotObservationSpec(
    version="da5-model-v1", hint_estimate=DA5_FIT_OBSERVATION.hint_estimate, hint_planner="none"
)
"""`da5-sdp-v1` without the hint: what a network trained on the deviation model's simulated
prints sees. Profile `da5-model`."""
DA5_HOME_OBSERVATION = SlotObservationSpec(
    version="da5-home-v1", hint_planner="home_nowcast", home=True
)
"""`da5-v1` behind the meter: the home's net load, its forecast and the owner's rules, with the
home `nowcast_mpc`'s hint. Profile `da5-home`."""
DA5_HOME_SDP_OBSERVATION = SlotObservationSpec(
    version="da5-home-sdp-v1", hint_planner="home_sdp", home=True
)
"""`da5-home-v1`'s rows with the hint planned by the home `sdp_mpc` on the bundle's deviation
model. Profile `da5-home-sdp`."""
DA_HOME_OBSERVATION = SlotObservationSpec(
    version="da-home-v1", hint_estimate=0.0, hint_planner="home_nowcast", home=True
)
"""`da5-home-v1`'s features at the hourly step, on hourly prices seen as flat prints
(IntraHourMarket.from_hourly): the net load of the last and next 12 hours, the hint planned
in hourly steps with the decided hour at its day-ahead price (estimate 0: no print of it is
known at its start; on the validation days Jun 21–30 2024 this hint saved $5.54 against
`last_day_ahead`'s $4.69, benchmarks/home_hourly.py). Profile `da-home`, for `rtp-battery
savings` on a year of hourly prices."""


class SlotObservationBuilder:
    """Builds `da5-v1` rows for one battery, on whatever market each view is of (the hint plans
    on the view's prices, in steps of the cadence; the daemon keeps one builder, the trainer
    one per run)."""

    def __init__(
        self,
        spec: SlotObservationSpec,
        battery: BatterySpec,
        cadence: Cadence = FIVE_MINUTES,
        deviation_model: DeviationModel | None = None,
        home_rule: HomeRule | None = None,
    ) -> None:
        self.spec = spec
        self.battery = battery
        self.cadence = cadence
        self.nowcast = NowcastPlanner(battery, spec.hint_carry, cadence)
        self.levels_kwh = self.nowcast.planner.levels_kwh
        self.deviation_model = deviation_model
        """The model an `sdp` hint plans on (the bundle's); unused by the other hints."""
        if spec.needs_deviation_model and deviation_model is None:
            raise ValueError(f"{spec.version} plans its hint on a deviation model; none given")
        if spec.needs_deviation_model and cadence != FIVE_MINUTES:
            raise ValueError(f"{spec.version}: sdp_mpc plans 5-minute slots only")
        self._sdp: dict[int, SdpPlanner] = {}
        self.home_rule = home_rule
        """The owner's rules a home row describes and its hint plans within."""
        self.home_nowcast: HomeNowcastPlanner | None = None
        self._home_sdp: dict[int, HomeSdpPlanner] = {}
        if spec.home:
            if home_rule is None:
                raise ValueError(f"{spec.version} describes a home: give the owner's rules")
            self.home_battery = HomeBattery(battery, home_rule, cadence)
            if spec.hint_planner == "home_nowcast":
                self.home_nowcast = HomeNowcastPlanner(self.home_battery, spec.hint_estimate)
            self.levels_kwh = self.home_battery.levels_kwh

    def build_levels(
        self,
        view: SlotView,
        charges_kwh: NDArray[np.float64] | None = None,
        known_net_kwh: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float32]:
        """One row per charge level (default: every reachable slot level) for this slot.

        A home row also needs `known_net_kwh`: the metered net load of the steps before this
        one, oldest first (a week of it for the forecasts to see every lag).
        """
        levels = self.levels_kwh if charges_kwh is None else np.asarray(charges_kwh)
        home_part = self._home_features(known_net_kwh)
        history = view.hourly_history(N_HOURLY)
        if not np.isfinite(history).all():
            raise ObservationError("the hourly window has missing hours")
        day_ahead = view.market.day_ahead_at(view.hour, DAY_AHEAD_HOURS)
        if day_ahead is None or not np.isfinite(day_ahead[0]):
            raise ObservationError("da5-v1 needs the day-ahead price of the decided hour")
        center = float(np.median(history))
        scale = max(float(np.mean(np.abs(history - center))), MIN_SCALE_CENTS_PER_KWH)

        def scaled(values: NDArray[np.float64]) -> NDArray[np.float64]:
            filled = np.where(np.isfinite(values), values, center)
            return np.asarray(np.clip((filled - center) / scale, -SCALED_LIMIT, SCALED_LIMIT))

        current = view.known_prints(view.hour)
        now = nowcast_hour_mean(view, self.spec.hint_estimate, float(day_ahead[0]))
        shared = np.concatenate(
            [
                scaled(history),
                [0.0],  # charge, per row below
                time_features(view.market.hour_start_utc(view.hour)),
                [view.slot / PRINTS_PER_HOUR],  # the fraction of the hour before the step
                scaled(day_ahead),
                np.isfinite(day_ahead),
                scaled(current),
                np.isfinite(current),
                scaled(_recent_prints(view)),
                scaled(np.array([now])) - scaled(np.array([day_ahead[0]])),
                home_part,
            ]
        )
        rows = np.empty((len(levels), self.spec.length), dtype=np.float32)
        rows[:, : shared.size] = shared
        rows[:, N_HOURLY] = levels / self.battery.capacity_kwh
        if self.spec.hint_planner != "none":
            rows[:, shared.size :] = self._hint(view, levels, scale, known_net_kwh)
        return rows

    def _home_features(self, known_net_kwh: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """The home part of a row (empty for the arbitrage specs)."""
        if not self.spec.home:
            return np.zeros(0)
        assert self.home_rule is not None  # checked in __init__
        if known_net_kwh is None or len(known_net_kwh) < HOME_STEPS:
            raise ObservationError(
                f"{self.spec.version} needs the home's metered net load of the last "
                f"{HOME_STEPS} steps"
            )
        per_hour = self.cadence.steps_per_hour
        to_power = per_hour / self.battery.max_energy_per_hour_kwh  # kWh a step → share of rating
        forecast = net_load_forecast(known_net_kwh, HOME_STEPS, 24 * per_hour)
        rule = [float(self.home_rule.export == name) for name in EXPORT_RULES]
        return np.concatenate(
            [
                known_net_kwh[-HOME_STEPS:] * to_power,
                forecast * to_power,
                rule,
                [float(self.home_rule.grid_charging)],
            ]
        )

    def _hint(
        self,
        view: SlotView,
        levels: NDArray[np.float64],
        scale: float,
        known_net_kwh: NDArray[np.float64] | None,
    ) -> NDArray[np.float64]:
        unit = scale * self.battery.max_energy_per_hour_kwh
        if self.spec.home:
            assert known_net_kwh is not None  # _home_features checked it
            # the nearest unit level of each charge (a live charge need not be on the grid)
            # (plan_hint_rows' arithmetic, without its search over 1,621 levels per row)
            units = np.clip(np.rint(levels * HOME_UNITS_PER_KWH), 0, len(self.levels_kwh) - 1)
            q = self._home_q(view, known_net_kwh, units.astype(np.int64))
            relative = q - q.max(axis=1, keepdims=True)
            return np.asarray(np.clip(relative / unit, -SCALED_LIMIT, 0.0), dtype=np.float64)
        if self.spec.hint_planner == "sdp":  # only the rows asked for: a decision asks one
            grid = self.levels_kwh
            nearest = np.unique(np.abs(grid[None, :] - levels[:, None]).argmin(axis=1))
            q = self._sdp_planner(view.latency_prints).q_table(view, nearest)
            return plan_hint_rows(q, grid[nearest], levels, unit)
        q = self.nowcast.q_table(view, self.spec.hint_estimate)
        return plan_hint_rows(q, self.nowcast.planner.levels_kwh, levels, unit)

    def _home_q(
        self, view: SlotView, known_net_kwh: NDArray[np.float64], units: NDArray[np.int64]
    ) -> NDArray[np.float64]:
        """The home planner's Q rows at those unit levels (the SDP computes only those: a
        decision asks one)."""
        if self.home_nowcast is not None:
            table = self.home_nowcast.q_table(view, known_net_kwh)
            home_q = None if table is None else table[units]
        else:
            home_q = self._home_sdp_planner(view.latency_prints).q_rows(view, known_net_kwh, units)
        if home_q is None:
            raise ObservationError(f"{self.spec.version} needs the hour's day-ahead price")
        return home_q

    def _home_sdp_planner(self, latency_prints: int) -> HomeSdpPlanner:
        """One home SDP per latency (its cached solve serves the run's slots)."""
        if latency_prints not in self._home_sdp:
            assert self.deviation_model is not None  # checked in __init__
            self._home_sdp[latency_prints] = HomeSdpPlanner(
                self.home_battery, self.deviation_model, latency_prints
            )
        return self._home_sdp[latency_prints]

    @property
    def hint_solves(self) -> int:
        """Backward inductions the `sdp` hint has run (one per day-ahead run; benchmarks and
        tests count them)."""
        planners = [*self._sdp.values(), *self._home_sdp.values()]
        return sum(planner.solves for planner in planners)

    def _sdp_planner(self, latency_prints: int) -> SdpPlanner:
        """One planner per latency (its cached solve serves every slot of a day-ahead run)."""
        if latency_prints not in self._sdp:
            assert self.deviation_model is not None  # checked in __init__
            self._sdp[latency_prints] = SdpPlanner(
                self.battery, self.deviation_model, latency_prints
            )
        return self._sdp[latency_prints]


def _recent_prints(view: SlotView) -> NDArray[np.float64]:
    """The `RECENT_PRINTS` newest known print positions, oldest first (NaN = missing)."""
    rows = [view.known_prints(h) for h in (view.hour - 2, view.hour - 1, view.hour)]
    flat = np.concatenate(rows)
    newest = 2 * PRINTS_PER_HOUR + view.slot - view.latency_prints  # exclusive
    return np.asarray(flat[newest - RECENT_PRINTS : newest])
