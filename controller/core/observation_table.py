"""Every observation of a period at every reachable charge level, built once.

Training and greedy evaluation never call the observation builder per step: the charge can only
take the planner's levels (6 in the paper profile), so the observation at (hour, level) is a
table lookup, and a greedy policy over a whole period is one batched forward pass over the
table plus a cheap roll-out along the DP's transition table. Rows come from
`ObservationBuilder.build_levels`, the function the daemon uses, so they are the live
observations bit for bit (a test checks it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import DecideFn
from controller.core.actions import Action
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.market import Period
from controller.core.observation import ObservationBuilder
from controller.core.optimum import Planner

__all__ = ["ObservationTable", "build_table", "greedy_walk", "table_decide_fn"]


@dataclass(frozen=True)
class ObservationTable:
    """rows[i, s] = observation deciding hour `first_index + i` at charge level `s`."""

    period: Period
    planner: Planner
    rows: NDArray[np.float32]
    rewards_cents: NDArray[np.float64]
    """rewards_cents[i, s, a]: the step reward of action a at level s in that hour."""

    @property
    def initial_state(self) -> int:
        """Level index of the battery's initial charge."""
        return self.planner.state_of(self.planner.spec.initial_charge_kwh)

    def greedy_states(self, actions: NDArray[np.int64]) -> tuple[NDArray[np.int64], float]:
        """Follow a greedy action table [hour, level] from the initial charge: actions, reward."""
        return greedy_walk(self.planner, self.rewards_cents, actions)


def greedy_walk(
    planner: Planner, rewards_cents: NDArray[np.float64], actions: NDArray[np.int64]
) -> tuple[NDArray[np.int64], float]:
    """Follow an action table [step, level] from the planner's initial charge along its
    transitions: the actions taken and the summed reward (hourly and slot tables alike)."""
    state = planner.state_of(planner.spec.initial_charge_kwh)
    taken = np.empty(len(actions), dtype=np.int64)
    total_cents = 0.0
    for i in range(len(actions)):
        action = int(actions[i, state])
        taken[i] = action
        total_cents += float(rewards_cents[i, state, action])
        state = int(planner.next_state[state, action])
    return taken, total_cents


def build_table(period: Period, builder: ObservationBuilder) -> ObservationTable:
    """Observation and reward tables of a period (rewards as in `accounting.step_reward_cents`)."""
    planner = builder.planner or Planner(builder.battery)
    market = period.market
    prices = market.prices.prices_cents_per_kwh
    n_hours = period.hours
    levels = planner.levels_kwh
    rows = np.empty((n_hours, len(levels), builder.spec.length), dtype=np.float32)
    rewards = np.empty((n_hours, len(levels), len(Action)))
    for i in range(n_hours):
        hour = period.first_index + i
        rows[i] = builder.build_levels(
            prices[:hour],
            levels,
            market.prices.hour_start_utc(hour),
            market.day_ahead_at(hour, WINDOW_HOURS) if builder.spec.needs_day_ahead else None,
        )
        rewards[i] = planner.step_rewards(float(prices[hour - 1]), float(prices[hour]))
    return ObservationTable(period, planner, rows, rewards)


def table_decide_fn(table: ObservationTable, actions: NDArray[np.int64]) -> DecideFn:
    """A `DecideFn` answering from a greedy action table, for `accounting.rollout` checks."""

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        row = len(known) - table.period.first_index
        return Action(int(actions[row, table.planner.state_of(charge_kwh)]))

    return decide
