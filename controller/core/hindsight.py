"""What perfect foresight would have earned over a past day, from the charge the day began with.

The owner's yardstick (the dashboard's "profit vs perfect foresight"): the same exact DP as the
optimum (`optimum.Planner`), over the day's billed hourly prices — stepped at the day's cadence
on its step battery (core/slots.py; the hour's is `battery.step`) — from the day's first charge,
with the same mark-to-market reward the ledger books. A live battery's charge need not be one
of the DP's levels; the nearest one stands in for it. Behind the meter (`home_hindsight_cents`)
the DP is the home's (home_optimum.py) on the day's metered net load of every step.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.core.battery import BatterySpec
from controller.core.cadence import Cadence
from controller.core.home import HOME_UNITS_PER_KWH, HomeBattery, HomeRule
from controller.core.home_optimum import HomePlanner
from controller.core.intra_hour import slot_prices
from controller.core.slots import SlotBattery

__all__ = ["hindsight_cents", "home_hindsight_cents"]


def hindsight_cents(
    spec: BatterySpec,
    previous_price_cents_per_kwh: float,
    prices_cents_per_kwh: NDArray[np.float64],
    start_charge_kwh: float,
    cadence: Cadence,
) -> float:
    """Best total reward over the hours `prices` (after `previous_price`) from the level
    nearest `start_charge_kwh`, in steps of `cadence`."""
    planner = SlotBattery(spec, cadence).planner()
    steps = slot_prices(prices_cents_per_kwh, cadence)
    values = planner.values(previous_price_cents_per_kwh, steps)
    level = int(np.argmin(np.abs(planner.levels_kwh - start_charge_kwh)))
    return float(values[level])


def home_hindsight_cents(
    spec: BatterySpec,
    rule: HomeRule,
    previous_price_cents_per_kwh: float,
    prices_cents_per_kwh: NDArray[np.float64],
    nets_kwh: NDArray[np.float64],
    start_charge_kwh: float,
    cadence: Cadence,
) -> float:
    """`hindsight_cents` behind the meter: `nets_kwh` holds every step's metered net load."""
    planner = HomePlanner(HomeBattery(spec, rule, cadence))
    steps = slot_prices(prices_cents_per_kwh, cadence)
    _, values = planner.backward(previous_price_cents_per_kwh, steps, nets_kwh, None)
    level = int(np.clip(round(start_charge_kwh * HOME_UNITS_PER_KWH), 0, len(values) - 1))
    return float(values[level])
