"""The battery behind the meter: what a command does in a home with its own load and solar.

The paper's battery trades 5 kW at the billed price as if nothing else were behind the meter. A
home battery shares the meter with the home: per step the home's *net load* `net_kwh` (load −
PV, negative when the panels make more than the home uses) reaches the meter whatever the
battery does, and the owner's rules limit what the battery may do with it (`HomeRule`):

- `export`: `"full"` — battery and PV energy may both leave the house (Tesla's "battery_ok");
  `"solar_only"` — PV may export, the battery only covers the home's net load ("pv_only", and
  what a Powerwall does in self-powered mode); `"none"` — nothing leaves the house, surplus PV
  the battery does not take is curtailed ("never").
- `grid_charging`: false means the battery charges from surplus PV only.

The meter's net energy `meter_kwh` is billed at the hour's price (ComEd's Hourly Pricing supply
charge), and an exported kWh is credited at the same price (a simplification of net metering;
docs/HOME.md says what is left out). A command's worth is what it changes on the meter, so a
step's `StepResult.grid_kwh` here is *the meter's energy with the command minus without it*
(the battery idle): the accounting of the arbitrage MDP (reward, cash, mark to market) then
holds unchanged, and with export `"full"`, grid charging and no load the home battery is the
arbitrage battery (a test checks the optimum).

Energy is kept in integer units of 1/120 kWh (`HOME_UNITS_PER_KWH`: 100 W for five minutes):
a move a limit cuts short (the load, the PV surplus, the room, the reserve) is rounded down to a
whole unit, never up, so the model never credits energy the battery did not move, and the
optimum is an exact DP over the unit grid (home_optimum.py). The paper battery's moves (5/12
kWh a slot, 5 kWh an hour) and levels are whole units, so its arbitrage moves are exact; a lossy
battery's full moves are rounded down by less than one unit (it stores ⌊5/12·√η·120⌋ units a
slot). The arrays are numpy so the DP steps every level at once with the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.battery import BatterySpec, StepResult
from controller.core.cadence import HOURLY, Cadence

__all__ = [
    "ARBITRAGE_RULE",
    "EXPORT_RULES",
    "HOME_UNITS_PER_KWH",
    "ExportRule",
    "HomeBattery",
    "HomeMoves",
    "HomeRule",
    "idle_meter_kwh",
]

ExportRule = Literal["full", "solar_only", "none"]
EXPORT_RULES: tuple[str, ...] = get_args(ExportRule)
HOME_UNITS_PER_KWH = 120
"""The home battery's energy unit: 1/120 kWh (see the module docstring)."""
_TOLERANCE_UNITS = 1e-6
"""Float slack when a kWh amount is turned into whole units (5/12 · 120 is 49.999…)."""


@dataclass(frozen=True)
class HomeRule:
    """The owner's rules for the battery behind the meter (`battery.export`,
    `battery.grid_charging` in the config)."""

    export: ExportRule = "full"
    grid_charging: bool = True

    def __post_init__(self) -> None:
        if self.export not in EXPORT_RULES:
            raise ValueError(
                f"battery.export must be one of {', '.join(EXPORT_RULES)}, got {self.export!r}"
            )

    @property
    def battery_exports(self) -> bool:
        """True when battery energy may leave the house."""
        return self.export == "full"

    @property
    def pv_exports(self) -> bool:
        """True when surplus PV may leave the house (else it is curtailed)."""
        return self.export != "none"

    def as_dict(self) -> dict[str, object]:
        """Manifest and payload form."""
        return {"export": self.export, "grid_charging": self.grid_charging}


ARBITRAGE_RULE = HomeRule()
"""Export everything, charge from the grid: with no load, the paper's arbitrage battery."""


def idle_meter_kwh(rule: HomeRule, net_kwh: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """The meter's energy of a step with the battery idle (or no battery at all): the net
    load, with surplus PV curtailed when nothing may be exported."""
    net = np.asarray(net_kwh, dtype=np.float64)
    return net if rule.pv_exports else np.maximum(net, 0.0)


def _units(kwh: float) -> int:
    """Whole units in `kwh`, rounded down (with float slack)."""
    return math.floor(kwh * HOME_UNITS_PER_KWH + _TOLERANCE_UNITS)


def _on_grid(kwh: float) -> bool:
    units = kwh * HOME_UNITS_PER_KWH
    return abs(units - round(units)) < _TOLERANCE_UNITS


@dataclass(frozen=True)
class HomeMoves:
    """What each action does from every level of `levels` in one step (level × action)."""

    next_units: NDArray[np.int64]
    meter_change_kwh: NDArray[np.float64]
    """The meter's energy with this action minus with the battery idle (`StepResult.grid_kwh`)."""
    discharged_kwh: NDArray[np.float64]
    """Energy taken out of the store (what the cycle cost is charged on)."""


class HomeBattery:
    """A battery behind the meter, stepped one step of a cadence at a time, in whole units."""

    def __init__(self, spec: BatterySpec, rule: HomeRule, cadence: Cadence = HOURLY) -> None:
        for name in ("capacity_kwh", "reserve_kwh", "initial_charge_kwh"):
            if not _on_grid(getattr(spec, name)):
                raise ValueError(
                    f"battery {name} {getattr(spec, name)} is not a whole number of "
                    f"1/{HOME_UNITS_PER_KWH} kWh; the home model keeps energy in those units"
                )
        self.spec = spec
        self.rule = rule
        self.cadence = cadence
        self.step_energy_kwh = spec.max_energy_per_hour_kwh / cadence.steps_per_hour
        self.eta = spec.one_way_efficiency
        self.capacity_units = round(spec.capacity_kwh * HOME_UNITS_PER_KWH)
        self.reserve_units = round(spec.reserve_kwh * HOME_UNITS_PER_KWH)
        self.initial_units = round(spec.initial_charge_kwh * HOME_UNITS_PER_KWH)
        self.charge_units_max = _units(self.step_energy_kwh * self.eta)
        """Units one full charging step stores (its grid side is at most the step's energy)."""
        self.discharge_units_max = _units(self.step_energy_kwh / self.eta)
        """Units one full discharging step draws (its grid side is at most the step's energy)."""

    @property
    def levels_kwh(self) -> NDArray[np.float64]:
        """Every level of the unit grid, empty to full."""
        return np.arange(self.capacity_units + 1) / HOME_UNITS_PER_KWH

    def units_of(self, charge_kwh: float) -> int:
        """The unit level of a charge (ValueError off the grid: never round a state)."""
        if not _on_grid(charge_kwh) or not 0 <= charge_kwh <= self.spec.capacity_kwh + 1e-9:
            raise ValueError(f"charge {charge_kwh} kWh is not a level of the home battery")
        return round(charge_kwh * HOME_UNITS_PER_KWH)

    def moves(self, levels: NDArray[np.int64], net_kwh: float) -> HomeMoves:
        """Every action from each unit level in `levels` (columns in `Action` order), in a
        step whose net load is `net_kwh` — the one implementation `step` and the DP share."""
        levels = np.asarray(levels, dtype=np.int64)
        charged = np.clip(self.capacity_units - levels, 0, self._charge_cap(net_kwh))
        discharged = np.clip(levels - self.reserve_units, 0, self._discharge_cap(net_kwh))
        moved = np.zeros((levels.size, 3), dtype=np.int64)
        moved[:, Action.CHARGE] = charged
        moved[:, Action.DISCHARGE] = -discharged
        battery_ac_kwh = np.zeros((levels.size, 3))
        battery_ac_kwh[:, Action.CHARGE] = charged / HOME_UNITS_PER_KWH / self.eta
        battery_ac_kwh[:, Action.DISCHARGE] = -discharged / HOME_UNITS_PER_KWH * self.eta
        out = np.zeros((levels.size, 3))
        out[:, Action.DISCHARGE] = discharged / HOME_UNITS_PER_KWH
        return HomeMoves(
            next_units=levels[:, None] + moved,
            meter_change_kwh=self._meter_change(battery_ac_kwh, net_kwh),
            discharged_kwh=out,
        )

    def _charge_cap(self, net_kwh: float) -> int:
        """Units a charging step may store: the step's energy, or only the surplus PV."""
        if self.rule.grid_charging:
            return self.charge_units_max
        return min(self.charge_units_max, _units(max(0.0, -net_kwh) * self.eta))

    def _discharge_cap(self, net_kwh: float) -> int:
        """Units a discharging step may draw: the step's energy, or only the net load."""
        if self.rule.battery_exports:
            return self.discharge_units_max
        return min(self.discharge_units_max, _units(max(0.0, net_kwh) / self.eta))

    def _meter_change(
        self, battery_ac_kwh: NDArray[np.float64], net_kwh: float
    ) -> NDArray[np.float64]:
        if self.rule.pv_exports:
            return battery_ac_kwh
        idle = max(net_kwh, 0.0)
        return np.maximum(net_kwh + battery_ac_kwh, 0.0) - idle

    def step(self, charge_kwh: float, action: Action | int, net_kwh: float) -> StepResult:
        """One step of `action` from `charge_kwh` (the scalar form of `moves`)."""
        moves = self.moves(np.array([self.units_of(charge_kwh)]), net_kwh)
        column = int(action)
        return StepResult(
            charge_kwh=int(moves.next_units[0, column]) / HOME_UNITS_PER_KWH,
            grid_kwh=float(moves.meter_change_kwh[0, column]),
            discharged_kwh=float(moves.discharged_kwh[0, column]),
        )
