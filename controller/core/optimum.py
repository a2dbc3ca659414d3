"""Perfect-foresight optimum: an exact dynamic programme over the reachable charge levels.

Method. From the initial charge, the battery can only ever reach a finite set of levels when
the per-hour energy and the capacity are commensurate; in the paper profile that set is
{0, 3.5, 5, 8.5, 10, 13.5} kWh. We enumerate it by breadth-first search over `battery.step`
(levels keyed to 1e-9 kWh), so the DP uses the very physics of the env and the daemon, and the
result is exact: no discretisation. With losses the set can grow large; past `max_states` we
stop and raise, naming the profile, instead of silently returning an approximation.

The same planner serves the MPC baselines: it accepts any price vector (a forecast) and returns
the first action, so "optimum" and "baseline" differ only in which prices they are given.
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

__all__ = ["OptimumResult", "Planner", "StateSpaceTooLarge", "best_of_actions", "perfect_foresight"]

_KEY_DIGITS = 9
_Rewards = Callable[[int], NDArray[np.float64]]
"""Step t's `step_rewards` (see `Planner._rewards_along`)."""


class StateSpaceTooLarge(ValueError):
    """The reachable charge levels exceed the DP's limit for this battery profile."""


def _key(charge_kwh: float) -> float:
    return round(charge_kwh, _KEY_DIGITS)


@dataclass(frozen=True)
class OptimumResult:
    """Best achievable total reward and one action sequence that achieves it."""

    value_cents: float
    actions: NDArray[np.int64]
    charge_levels_kwh: NDArray[np.float64]

    @property
    def value_usd(self) -> float:
        """Optimum in dollars."""
        return self.value_cents / 100.0


StepFn = Callable[[float, Action], StepResult]
"""step(charge_kwh, action) -> what one decision period does (an hour, or a 5-minute slot)."""


class Planner:
    """DP over the reachable charge levels of one battery spec (transition tables built once).

    One step is an hour (`battery.step`) unless `step` says else: core/slots.py plans 5-minute
    slots with the same code by passing its slot battery's step.
    """

    def __init__(
        self, spec: BatterySpec, max_states: int = 2000, step: StepFn | None = None
    ) -> None:
        self.spec = spec
        self._step: StepFn = step or (lambda level, action: battery.step(spec, level, action))
        levels = self._reachable_levels(spec, max_states, self._step)
        self.levels_kwh = np.array(levels)
        index = {_key(level): i for i, level in enumerate(levels)}
        n_actions = len(Action)
        self.next_state = np.zeros((len(levels), n_actions), dtype=np.int64)
        self.holding_kwh = np.repeat(self.levels_kwh[:, None], n_actions, axis=1)
        self.loss_kwh = np.zeros((len(levels), n_actions))
        self.cycle_cents = np.zeros((len(levels), n_actions))
        for s, level in enumerate(levels):
            for action in Action:
                result = self._step(level, action)
                self.next_state[s, action] = index[_key(result.charge_kwh)]
                self.loss_kwh[s, action] = result.charge_kwh - level - result.grid_kwh
                self.cycle_cents[s, action] = spec.cycle_cost_cents_per_kwh * result.discharged_kwh

    @staticmethod
    def _reachable_levels(spec: BatterySpec, max_states: int, step: StepFn) -> list[float]:
        start = spec.initial_charge_kwh
        seen = {_key(start): start}
        frontier = [start]
        while frontier:
            level = frontier.pop()
            for action in Action:
                nxt = step(level, action).charge_kwh
                if _key(nxt) not in seen:
                    seen[_key(nxt)] = nxt
                    frontier.append(nxt)
                    if len(seen) > max_states:
                        raise StateSpaceTooLarge(
                            f"more than {max_states} reachable charge levels for {spec}; the "
                            "exact DP supports commensurate capacity/power/efficiency only"
                        )
        return sorted(seen.values())

    def state_of(self, charge_kwh: float) -> int:
        """Index of a reachable charge level (ValueError if the level is not reachable)."""
        matches = np.flatnonzero(np.abs(self.levels_kwh - charge_kwh) < 10.0**-_KEY_DIGITS * 10)
        if matches.size == 0:
            raise ValueError(f"charge {charge_kwh} kWh is not a reachable level")
        return int(matches[0])

    def step_rewards(self, previous_price: float, price: float) -> NDArray[np.float64]:
        """Reward of every (level, action) in an hour priced `price` after `previous_price`."""
        holding = self.holding_kwh * (price - previous_price)
        return holding + self.loss_kwh * price - self.cycle_cents

    def _rewards_along(self, previous_price: float, prices: NDArray[np.float64]) -> _Rewards:
        """`step_rewards` of each step of `prices`, computed once per run of equal prices.

        A slot plan prices twelve slots of an hour alike: the steps after the first of such a
        run all compute `step_rewards(p, p)`, so they share one array, bit for bit what it
        gives (the same arithmetic on the same numbers).
        """
        steady: dict[float, NDArray[np.float64]] = {}

        def rewards(t: int) -> NDArray[np.float64]:
            before = float(prices[t - 1]) if t > 0 else previous_price
            price = float(prices[t])
            if before != price:
                return self.step_rewards(before, price)
            if price not in steady:
                steady[price] = self.step_rewards(price, price)
            return steady[price]

        return rewards

    def q_table(
        self,
        previous_price: float,
        prices: NDArray[np.float64],
        terminal_value: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """Best total reward of each (start level, first action), given the steps ahead.

        `terminal_value` (per level) is what the plan is worth after the last step, relative to
        holding at the last price; none = 0, i.e. the stored energy valued at the last price.
        """
        value = np.zeros(len(self.levels_kwh)) if terminal_value is None else terminal_value
        q = np.zeros_like(self.next_state, dtype=np.float64)
        rewards = self._rewards_along(previous_price, prices)
        for t in range(len(prices) - 1, -1, -1):
            q = rewards(t) + value[self.next_state]
            value = best_of_actions(q)
        return q

    def values(
        self,
        previous_price: float,
        prices: NDArray[np.float64],
        terminal_value: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """Best total reward from each level (the max of `q_table` over first actions)."""
        if len(prices) == 0:
            return np.zeros(len(self.levels_kwh)) if terminal_value is None else terminal_value
        return np.asarray(self.q_table(previous_price, prices, terminal_value).max(axis=1))

    def q_values(
        self, previous_price: float, prices: NDArray[np.float64], start_charge_kwh: float
    ) -> NDArray[np.float64]:
        """Best total reward of each first action, given prices of the hours ahead."""
        q = self.q_table(previous_price, prices)
        return np.asarray(q[self.state_of(start_charge_kwh)])

    def first_action(
        self, previous_price: float, prices: NDArray[np.float64], start_charge_kwh: float
    ) -> Action:
        """First action of an optimal plan (ties go to idle, then charge)."""
        return Action(int(np.argmax(self.q_values(previous_price, prices, start_charge_kwh))))

    def solve(self, previous_price: float, prices: NDArray[np.float64]) -> OptimumResult:
        """Optimal plan from the spec's initial charge over `prices`."""
        n = len(prices)
        n_states = len(self.levels_kwh)
        choice = np.zeros((n, n_states), dtype=np.int64)
        value = np.zeros(n_states)
        rewards = self._rewards_along(previous_price, prices)
        for t in range(n - 1, -1, -1):
            q = rewards(t) + value[self.next_state]
            choice[t] = q.argmax(axis=1)
            value = best_of_actions(q)
        state = self.state_of(self.spec.initial_charge_kwh)
        best = float(value[state])
        actions = np.zeros(n, dtype=np.int64)
        charges = np.zeros(n)
        for t in range(n):
            actions[t] = choice[t, state]
            charges[t] = self.levels_kwh[state]
            state = int(self.next_state[state, actions[t]])
        return OptimumResult(best, actions, charges)


def best_of_actions(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """`q.max(axis=1)` as elementwise maxima of the action columns: the same numbers (a max is
    exact, NaN propagates alike) in a third of the time on a table this narrow."""
    best = q[:, 0]
    for action in range(1, q.shape[1]):
        best = np.maximum(best, q[:, action])
    return np.asarray(best)


def perfect_foresight(
    series: HourlyPriceSeries, spec: BatterySpec, first_index: int = 48
) -> OptimumResult:
    """Optimum over hours [first_index, end) of a gap-free series, as evaluated by `rollout`."""
    series.require_no_gaps()
    prices = series.prices_cents_per_kwh
    return Planner(spec).solve(float(prices[first_index - 1]), prices[first_index:])
