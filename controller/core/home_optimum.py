"""The exact optimum of the battery behind the meter: a DP whose transitions change every step.

The arbitrage planner (optimum.py) builds its transition table once, because a command does the
same thing every hour. Behind the meter it does not: how far a discharge goes depends on the
home's net load that step (home.py). So the planner here rebuilds the (level, action) tables
from `HomeBattery.moves` for each step's net load (cached per distinct value: a home with no
load or PV has one), over every level of the 1/120 kWh unit grid, and runs the same backward
recursion with the same reward (accounting.py: the change of asset value, marked to market at
the step's price). It is exact on that grid; a test checks it against enumerating every
command sequence of a small case, and against the arbitrage optimum for export "full" with no
load.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.home import HOME_UNITS_PER_KWH, HomeBattery
from controller.core.optimum import OptimumResult, best_of_actions

__all__ = ["HomePlanner", "StepTables"]

_CACHE_LIMIT = 256
"""Distinct net loads whose tables are kept (~155 kB each at 1,621 levels; cleared when full).
A plan re-solved every step meets the same forecast values again; a home with no load has
one."""


@dataclass(frozen=True)
class StepTables:
    """Every (level, action) of one step: the next level, the meter's change and the energy
    lost (both kWh) and the cycle cost (cents)."""

    next_state: NDArray[np.int64]
    meter_change_kwh: NDArray[np.float64]
    loss_kwh: NDArray[np.float64]
    cycle_cents: NDArray[np.float64]


class HomePlanner:
    """DP over the home battery's unit levels with per-step transitions."""

    def __init__(self, battery: HomeBattery) -> None:
        self.battery = battery
        self.levels = np.arange(battery.capacity_units + 1, dtype=np.int64)
        self.levels_kwh = self.levels / HOME_UNITS_PER_KWH
        self._cache: dict[float, StepTables] = {}

    def tables(self, net_kwh: float) -> StepTables:
        """The step tables for a step whose net load is `net_kwh` (cached)."""
        key = float(net_kwh)
        found = self._cache.get(key)
        if found is not None:
            return found
        if len(self._cache) >= _CACHE_LIMIT:
            self._cache.clear()
        moves = self.battery.moves(self.levels, key)
        moved_kwh = (moves.next_units - self.levels[:, None]) / HOME_UNITS_PER_KWH
        tables = StepTables(
            moves.next_units,
            moves.meter_change_kwh,
            moved_kwh - moves.meter_change_kwh,
            self.battery.spec.cycle_cost_cents_per_kwh * moves.discharged_kwh,
        )
        self._cache[key] = tables
        return tables

    def step_rewards(
        self, tables: StepTables, previous_price: float, price: float
    ) -> NDArray[np.float64]:
        """Reward of every (level, action) in a step priced `price` after `previous_price`."""
        holding = self.levels_kwh[:, None] * (price - previous_price)
        return holding + tables.loss_kwh * price - tables.cycle_cents

    def backward(
        self,
        previous_price: float,
        prices: NDArray[np.float64],
        nets_kwh: NDArray[np.float64],
        terminal_value: NDArray[np.float64] | None,
        on_step: Callable[[int, NDArray[np.float64]], None] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Backward recursion over the steps: (the first step's Q table, its values).

        `on_step(t, q)` sees each step's Q table (level × action) as it is computed, so a
        caller can keep the plan's choices (`solve`) or the whole plan (home_planners.py).
        """
        if len(prices) != len(nets_kwh) or len(prices) == 0:
            raise ValueError("a plan needs one net load per priced step, and at least one step")
        value = np.zeros(len(self.levels)) if terminal_value is None else terminal_value
        q = np.zeros((len(self.levels), len(Action)))
        for t in range(len(prices) - 1, -1, -1):
            tables = self.tables(float(nets_kwh[t]))
            before = float(prices[t - 1]) if t > 0 else previous_price
            q = self.step_rewards(tables, before, float(prices[t])) + value[tables.next_state]
            value = best_of_actions(q)
            if on_step is not None:
                on_step(t, q)
        return q, value

    def q_values(
        self,
        previous_price: float,
        prices: NDArray[np.float64],
        nets_kwh: NDArray[np.float64],
        start_charge_kwh: float,
    ) -> NDArray[np.float64]:
        """Best total reward of each first action from `start_charge_kwh`."""
        q, _ = self.backward(previous_price, prices, nets_kwh, None)
        return np.asarray(q[self.battery.units_of(start_charge_kwh)])

    def first_action(
        self,
        previous_price: float,
        prices: NDArray[np.float64],
        nets_kwh: NDArray[np.float64],
        start_charge_kwh: float,
    ) -> Action:
        """First action of an optimal plan (ties go to idle, then charge: the action order)."""
        q = self.q_values(previous_price, prices, nets_kwh, start_charge_kwh)
        return Action(int(np.argmax(q)))

    def solve(
        self,
        previous_price: float,
        prices: NDArray[np.float64],
        nets_kwh: NDArray[np.float64],
        terminal_value: NDArray[np.float64] | None = None,
    ) -> OptimumResult:
        """Optimal plan from the battery's initial charge over the priced steps.

        `terminal_value` (per level, relative to holding at the last price) defaults to 0: the
        stored energy keeps its value at the last price, as every rollout's profit counts it.
        """
        choice = np.zeros((len(prices), len(self.levels)), dtype=np.uint8)

        def keep(t: int, q: NDArray[np.float64]) -> None:
            choice[t] = q.argmax(axis=1)

        _, value = self.backward(previous_price, prices, nets_kwh, terminal_value, keep)
        state = self.battery.initial_units
        best = float(value[state])
        actions = np.zeros(len(prices), dtype=np.int64)
        charges = np.zeros(len(prices))
        for t in range(len(prices)):
            actions[t] = choice[t, state]
            charges[t] = self.levels_kwh[state]
            state = int(self.tables(float(nets_kwh[t])).next_state[state, actions[t]])
        return OptimumResult(best, actions, charges)
