"""The step inside the hour: the battery stepped per step, and the one timing model of the prints.

Battery. A step of a cadence (core/cadence.py) moves at most `max_energy_per_hour_kwh /
steps_per_hour` across the inverter (5 kW × 5 min = 5/12 kWh for a 5-minute slot, 5/4 kWh for
15 minutes), the last step before full or empty clipped, as `battery.step` clips an hour. For a
loss-free battery whose capacity, reserve, start and step energy are whole multiples of 1/12 kWh
(the paper's: 162, 0, 0 and 5 units a 5-minute slot) the charge is kept in integer units of
1/12 kWh, so twelve slots of charging are exactly 5 kWh and a year of slots never drifts. Any
other battery (the lossy one) is stepped by `battery.step` on a per-step spec; its reachable
levels stay finite (835 for `lossy`) and the optimum's enumeration limit still applies.

Timing (`SlotTiming`). A print becomes known `publication_delay_s` after its interval ends; the
decision of a step is taken `decision_delay_s` after the step starts, and until then the battery
holds the previous command. ComEd does not document its publication delay, so the default
assumes a print may take up to a whole interval (300 s) to appear: each decision uses the prints
through the interval *before* the one that has just ended (a one-print latency), and never
counts on a print that might not be there yet. Decided 30 s into the slot, the command still
covers the slot; accounting books each slot's energy to the command decided for it. Offline
evaluation, training, the benchmarks, the daemon's `5min` cadence and the replay's ComEd
stand-in all read these two numbers from here (`comed.publication_delay_s`,
`schedule.decision_delay_s`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from controller.core import battery
from controller.core.actions import Action
from controller.core.battery import BatterySpec, StepResult
from controller.core.cadence import FIVE_MINUTES, PRINT_S, Cadence
from controller.core.optimum import Planner

__all__ = ["DEFAULT_TIMING", "SLOT_S", "SlotBattery", "SlotTiming"]

SLOT_S = PRINT_S
"""The `5min` cadence's step (= one print's interval)."""
UNITS_PER_KWH = 12
"""Exact charge unit: 1/12 kWh (5 kW for one minute)."""
PUBLICATION_DELAY_S = 300
DECISION_DELAY_S = 30


@dataclass(frozen=True)
class SlotTiming:
    """When prints become known and when each slot is decided (see the module docstring)."""

    publication_delay_s: int = PUBLICATION_DELAY_S
    decision_delay_s: int = DECISION_DELAY_S

    def __post_init__(self) -> None:
        if self.publication_delay_s < 0:
            raise ValueError("publication_delay_s must be >= 0")
        if not 0 <= self.decision_delay_s < PRINT_S:
            raise ValueError(f"decision_delay_s must be in [0, {PRINT_S})")

    @property
    def latency_prints(self) -> int:
        """Ended intervals whose print is not yet known at a decision (0 = the last one is)."""
        return max(0, math.ceil((self.publication_delay_s - self.decision_delay_s) / PRINT_S))

    def decision_utc(self, slot_start_utc: int) -> int:
        """When the slot starting at `slot_start_utc` is decided."""
        return slot_start_utc + self.decision_delay_s

    def known_through_end_utc(self, slot_start_utc: int) -> int:
        """Latest interval end whose print is known at that slot's decision."""
        return slot_start_utc - self.latency_prints * PRINT_S

    def print_known_utc(self, interval_end_utc: int) -> int:
        """When a print of an interval ending then becomes known (the replay serves it then)."""
        return interval_end_utc + self.publication_delay_s


DEFAULT_TIMING = SlotTiming()


def _whole_units(kwh: float) -> bool:
    units = kwh * UNITS_PER_KWH
    return abs(units - round(units)) < 1e-9


class SlotBattery:
    """A battery stepped one step of a cadence at a time (exact units when the spec allows)."""

    def __init__(self, spec: BatterySpec, cadence: Cadence = FIVE_MINUTES) -> None:
        self.spec = spec
        self.cadence = cadence
        self.slot_energy_kwh = spec.max_energy_per_hour_kwh / cadence.steps_per_hour
        self.slot_spec = replace(spec, max_energy_per_hour_kwh=self.slot_energy_kwh)
        """The spec with one slot's energy as its per-step limit (for `battery.step`)."""
        energies = (spec.capacity_kwh, spec.reserve_kwh, spec.initial_charge_kwh)
        self.exact = (
            cadence.decides_inside_the_hour  # an hour is the paper's `battery.step`, unchanged
            and spec.round_trip_efficiency == 1.0
            and all(_whole_units(e) for e in (*energies, self.slot_energy_kwh))
        )
        self._capacity_units = round(spec.capacity_kwh * UNITS_PER_KWH)
        self._reserve_units = round(spec.reserve_kwh * UNITS_PER_KWH)
        self._slot_units = round(self.slot_energy_kwh * UNITS_PER_KWH)

    def step(self, charge_kwh: float, action: Action | int) -> StepResult:
        """One slot of `action` from `charge_kwh`."""
        if not self.exact:
            return battery.step(self.slot_spec, charge_kwh, action)
        action = Action(int(action))
        units = round(charge_kwh * UNITS_PER_KWH)
        after = units  # charging when full or discharging at the floor does nothing
        if action is Action.CHARGE and units < self._capacity_units:
            after = min(self._capacity_units, units + self._slot_units)
        elif action is Action.DISCHARGE and units > self._reserve_units:
            after = max(self._reserve_units, units - self._slot_units)
        return StepResult(
            charge_kwh=after / UNITS_PER_KWH,
            grid_kwh=(after - units) / UNITS_PER_KWH,
            discharged_kwh=max(0, units - after) / UNITS_PER_KWH,
        )

    def planner(self) -> Planner:
        """The exact DP over this battery's reachable levels at its cadence (at the hourly
        cadence `optimum.Planner(spec)` itself)."""
        return Planner(self.spec, step=self.step)
