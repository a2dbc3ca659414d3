"""The 5-minute slot: the battery stepped per slot, and the one timing model of the `5min` cadence.

Battery. A slot moves at most `max_energy_per_hour_kwh / 12` across the inverter (5 kW × 5 min
= 5/12 kWh), the last slot before full or empty clipped, as `battery.step` clips an hour. For a
loss-free battery whose capacity, reserve, start and slot energy are whole multiples of 1/12 kWh
(the paper's: 162, 0, 0 and 5 units) the charge is kept in integer units of 1/12 kWh, so twelve
slots of charging are exactly 5 kWh and a year of slots never drifts. Any other battery (the
lossy one) is stepped by `battery.step` on a per-slot spec; its reachable levels stay finite
(835 for `lossy`) and the optimum's enumeration limit still applies.

Timing (`SlotTiming`). A print becomes known `publication_delay_s` after its interval ends; the
decision of a slot is taken `decision_delay_s` after the slot starts, and until then the battery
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
from controller.core.optimum import Planner
from controller.core.prints import PRINTS_PER_HOUR
from controller.core.timestamps import FIVE_MINUTES_S

SLOTS_PER_HOUR = PRINTS_PER_HOUR
SLOT_S = FIVE_MINUTES_S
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
        if not 0 <= self.decision_delay_s < SLOT_S:
            raise ValueError(f"decision_delay_s must be in [0, {SLOT_S})")

    @property
    def latency_prints(self) -> int:
        """Ended intervals whose print is not yet known at a decision (0 = the last one is)."""
        return max(0, math.ceil((self.publication_delay_s - self.decision_delay_s) / SLOT_S))

    def decision_utc(self, slot_start_utc: int) -> int:
        """When the slot starting at `slot_start_utc` is decided."""
        return slot_start_utc + self.decision_delay_s

    def known_through_end_utc(self, slot_start_utc: int) -> int:
        """Latest interval end whose print is known at that slot's decision."""
        return slot_start_utc - self.latency_prints * SLOT_S

    def print_known_utc(self, interval_end_utc: int) -> int:
        """When a print of an interval ending then becomes known (the replay serves it then)."""
        return interval_end_utc + self.publication_delay_s


DEFAULT_TIMING = SlotTiming()


def _whole_units(kwh: float) -> bool:
    units = kwh * UNITS_PER_KWH
    return abs(units - round(units)) < 1e-9


class SlotBattery:
    """A battery stepped one 5-minute slot at a time (exact units when the spec allows)."""

    def __init__(self, spec: BatterySpec) -> None:
        self.spec = spec
        self.slot_energy_kwh = spec.max_energy_per_hour_kwh / SLOTS_PER_HOUR
        self.slot_spec = replace(spec, max_energy_per_hour_kwh=self.slot_energy_kwh)
        """The spec with one slot's energy as its per-step limit (for `battery.step`)."""
        energies = (spec.capacity_kwh, spec.reserve_kwh, spec.initial_charge_kwh)
        self.exact = spec.round_trip_efficiency == 1.0 and all(
            _whole_units(e) for e in (*energies, self.slot_energy_kwh)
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
        """The exact DP over this battery's reachable slot levels."""
        return Planner(self.spec, step=self.step)
