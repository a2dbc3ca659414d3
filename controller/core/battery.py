"""Battery physics: one hour of charge / discharge / idle.

The paper profile is a 13.5 kWh store that moves at most 5 kWh per hour, loss-free, from
empty. Other profiles add a round-trip efficiency (split evenly as sqrt(eta) on the way in and
on the way out), a cycle cost per kWh discharged from the store, and a reserve floor that
discharge never goes below. All energies are kWh; `max_energy_per_hour_kwh` bounds the energy
crossing the inverter (grid side) in one hour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.core.actions import Action

__all__ = ["PAPER_BATTERY", "BatterySpec", "StepResult", "step"]


@dataclass(frozen=True)
class BatterySpec:
    """Static battery parameters. Defaults are the paper's Powerwall-class battery."""

    capacity_kwh: float = 13.5
    max_energy_per_hour_kwh: float = 5.0
    round_trip_efficiency: float = 1.0
    cycle_cost_cents_per_kwh: float = 0.0
    reserve_kwh: float = 0.0
    initial_charge_kwh: float = 0.0

    def __post_init__(self) -> None:
        checks = [
            (self.capacity_kwh > 0, "capacity_kwh must be > 0"),
            (self.max_energy_per_hour_kwh > 0, "max_energy_per_hour_kwh must be > 0"),
            (0 < self.round_trip_efficiency <= 1, "round_trip_efficiency must be in (0, 1]"),
            (self.cycle_cost_cents_per_kwh >= 0, "cycle_cost_cents_per_kwh must be >= 0"),
            (0 <= self.reserve_kwh < self.capacity_kwh, "reserve_kwh must be in [0, capacity)"),
            (0 <= self.initial_charge_kwh <= self.capacity_kwh, "initial charge out of range"),
        ]
        for ok, message in checks:
            if not (ok and all(math.isfinite(v) for v in self.as_dict().values())):
                raise ValueError(f"invalid battery spec: {message}")

    @property
    def one_way_efficiency(self) -> float:
        """Efficiency of each direction; their product is the round-trip efficiency."""
        return math.sqrt(self.round_trip_efficiency)

    def as_dict(self) -> dict[str, float]:
        """Plain dict for manifests and payloads."""
        return {
            "capacity_kwh": self.capacity_kwh,
            "max_energy_per_hour_kwh": self.max_energy_per_hour_kwh,
            "round_trip_efficiency": self.round_trip_efficiency,
            "cycle_cost_cents_per_kwh": self.cycle_cost_cents_per_kwh,
            "reserve_kwh": self.reserve_kwh,
            "initial_charge_kwh": self.initial_charge_kwh,
        }


PAPER_BATTERY = BatterySpec()


@dataclass(frozen=True)
class StepResult:
    """What one hour did. `grid_kwh` > 0 is bought from the grid, < 0 is sold to it."""

    charge_kwh: float
    grid_kwh: float
    discharged_kwh: float


def step(spec: BatterySpec, charge_kwh: float, action: Action | int) -> StepResult:
    """Apply `action` for one hour from `charge_kwh`.

    Charging when full or discharging at the floor is allowed and does nothing (paper MDP).
    """
    action = Action(int(action))
    eta = spec.one_way_efficiency
    if action is Action.CHARGE:
        room_kwh = max(0.0, spec.capacity_kwh - charge_kwh)
        grid_kwh = min(spec.max_energy_per_hour_kwh, room_kwh / eta)
        stored_in_kwh = min(room_kwh, grid_kwh * eta)
        # room / eta * eta can round one ulp above the room: never report more than full
        charged_kwh = min(spec.capacity_kwh, charge_kwh + stored_in_kwh)
        return StepResult(charge_kwh=charged_kwh, grid_kwh=grid_kwh, discharged_kwh=0.0)
    if action is Action.DISCHARGE:
        available_kwh = max(0.0, charge_kwh - spec.reserve_kwh)
        stored_out_kwh = min(available_kwh, spec.max_energy_per_hour_kwh / eta)
        return StepResult(
            charge_kwh=charge_kwh - stored_out_kwh,
            grid_kwh=-stored_out_kwh * eta,
            discharged_kwh=stored_out_kwh,
        )
    return StepResult(charge_kwh=charge_kwh, grid_kwh=0.0, discharged_kwh=0.0)
