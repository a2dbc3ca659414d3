"""Rewards, the cash ledger, and rolling a policy over a price series.

Reward is the change in asset value (cash + stored energy at the latest known price):
`r_h = w_h (p_h - p_{h-1})` in the paper profile, plus, with losses, the energy lost in the
hour valued at `p_h`, minus the cycle cost. Summed over an episode, reward equals the cash P&L
plus the final stored energy valued at the last price; `RolloutResult` exposes both sides so
tests can check the identity.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core import battery
from controller.core.actions import Action
from controller.core.battery import BatterySpec, StepResult
from controller.core.prices import HourlyPriceSeries

__all__ = ["DecideFn", "RolloutResult", "rollout", "step_cash_cents", "step_reward_cents"]

# decide(known_prices_up_to_h_minus_1, charge_kwh) -> action for hour h
DecideFn = Callable[[NDArray[np.float64], float], Action | int]


def step_reward_cents(
    spec: BatterySpec,
    charge_before_kwh: float,
    result: StepResult,
    price_cents_per_kwh: float,
    previous_price_cents_per_kwh: float,
) -> float:
    """Change of asset value over one hour, in cents."""
    holding = charge_before_kwh * (price_cents_per_kwh - previous_price_cents_per_kwh)
    loss_kwh = result.charge_kwh - charge_before_kwh - result.grid_kwh  # 0 when loss-free
    cycle = spec.cycle_cost_cents_per_kwh * result.discharged_kwh
    return holding + (loss_kwh * price_cents_per_kwh if loss_kwh else 0.0) - cycle


def step_cash_cents(spec: BatterySpec, result: StepResult, price_cents_per_kwh: float) -> float:
    """Cash flow of one hour: energy sold minus energy bought, minus the cycle cost."""
    return (
        -result.grid_kwh * price_cents_per_kwh
        - spec.cycle_cost_cents_per_kwh * result.discharged_kwh
    )


@dataclass(frozen=True)
class RolloutResult:
    """Hour-by-hour record of one policy on one series (index = hour index in the series)."""

    first_index: int
    actions: NDArray[np.int64]
    charge_before_kwh: NDArray[np.float64]
    grid_kwh: NDArray[np.float64]
    reward_cents: NDArray[np.float64]
    cash_cents: NDArray[np.float64]
    final_charge_kwh: float
    final_price_cents_per_kwh: float
    initial_value_cents: float

    @property
    def total_reward_cents(self) -> float:
        """Sum of per-step rewards."""
        return float(self.reward_cents.sum())

    @property
    def cash_pnl_cents(self) -> float:
        """Net cash from trading."""
        return float(self.cash_cents.sum())

    @property
    def final_stored_value_cents(self) -> float:
        """Stored energy at the end valued at the last price."""
        return self.final_charge_kwh * self.final_price_cents_per_kwh

    @property
    def profit_usd(self) -> float:
        """The reported profit: total reward (= cash P&L + final stored value) in dollars."""
        return self.total_reward_cents / 100.0


def rollout(
    series: HourlyPriceSeries,
    spec: BatterySpec,
    decide: DecideFn,
    first_index: int = 48,
    last_index: int | None = None,
) -> RolloutResult:
    """Run `decide` hour by hour over hours [first_index, last_index) of a gap-free series.

    `decide` sees only the prices of hours before the one it decides (causal by construction).
    """
    series.require_no_gaps()
    prices = series.prices_cents_per_kwh
    end = len(series) if last_index is None else last_index
    if not 1 <= first_index < end <= len(series):
        raise ValueError(f"need 1 <= first_index < last_index <= {len(series)}")
    n = end - first_index
    actions = np.zeros(n, dtype=np.int64)
    charges = np.zeros(n)
    grids = np.zeros(n)
    rewards = np.zeros(n)
    cash = np.zeros(n)
    charge = spec.initial_charge_kwh
    for offset in range(n):
        hour = first_index + offset
        action = Action(int(decide(prices[:hour], charge)))
        result = battery.step(spec, charge, action)
        actions[offset], charges[offset], grids[offset] = int(action), charge, result.grid_kwh
        rewards[offset] = step_reward_cents(spec, charge, result, prices[hour], prices[hour - 1])
        cash[offset] = step_cash_cents(spec, result, prices[hour])
        charge = result.charge_kwh
    return RolloutResult(
        first_index,
        actions,
        charges,
        grids,
        rewards,
        cash,
        charge,
        float(prices[end - 1]),
        spec.initial_charge_kwh * float(prices[first_index - 1]),
    )
