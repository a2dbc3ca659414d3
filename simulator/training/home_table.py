"""The 5-minute table of a battery behind the meter, and its policy as a step rule.

A home battery has 1,621 levels (core/home.py's 1/120 kWh units) and a command's next level
depends on each step's net load, so the table keeps, per step, the part of the row every level
shares (built by the daemon's `SlotObservationBuilder` through a `SlotView` with the timing
model's latency and the metered net load before the step), the plan hint of every level, and
every level's transitions and rewards from the exact home DP's step tables (the same
`HomePlanner.tables` the optimum uses, each step billed at its hour's mean). `observe` builds
the rows a batch asks for — equal to `build_levels`' rows, which a test checks — and a greedy
walk through it scores what `home_rollout` scores for the same network.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from controller.core.actions import Action
from controller.core.home import HomeBattery
from controller.core.home_nowcast import step_inputs
from controller.core.home_optimum import HomePlanner
from controller.core.home_rollout import HomeMarket, StepDecideFn
from controller.core.intra_hour import IntraHourMarket
from controller.core.slot_observation import HOME_STEPS, N_HOURLY, SlotObservationBuilder
from controller.core.slots import DEFAULT_TIMING, SlotTiming
from simulator.training.slot_table import QForward
from simulator.training.table_access import Forward

__all__ = ["HomeSlotTable", "build_home_table", "home_policy_decide"]

HINT_SIZE = 3


@dataclass(frozen=True)
class HomeSlotTable:
    """Steps of a home market, each at every unit level (a `StepTable` for fast_dqn)."""

    shared: NDArray[np.float32]
    """shared[i]: step i's row without the charge and the hint."""
    hints: NDArray[np.float32]
    """hints[i, s]: the plan hint at level s."""
    next_states: NDArray[np.int16]
    rewards_cents: NDArray[np.float64]
    levels_kwh: NDArray[np.float64]
    capacity_kwh: float
    initial_state: int

    @property
    def n_steps(self) -> int:
        """Decisions in the episode."""
        return int(self.shared.shape[0])

    @property
    def n_levels(self) -> int:
        """Unit levels, empty to full."""
        return int(self.levels_kwh.shape[0])

    def observe(self, steps: NDArray[np.int64], states: NDArray[np.int64]) -> NDArray[np.float32]:
        """The rows of those (step, level) pairs, as `build_levels` builds them."""
        rows = np.concatenate([self.shared[steps], self.hints[steps, states]], axis=1)
        rows[:, N_HOURLY] = self.levels_kwh[states] / self.capacity_kwh
        return rows

    def greedy_reward(self, mlp: Forward) -> float:
        """Follow the network's greedy action from the initial level, one step at a time."""
        state, total = self.initial_state, 0.0
        for i in range(self.n_steps):
            row = self.observe(np.array([i]), np.array([state]))
            action = int(mlp.forward(row).argmax(axis=1)[0])
            total += float(self.rewards_cents[i, state, action])
            state = int(self.next_states[i, state, action])
        return total


def build_home_table(
    builder: SlotObservationBuilder,
    prints: IntraHourMarket,
    home: HomeMarket,
    first_hour: int,
    history_net_kwh: NDArray[np.float64],
    timing: SlotTiming = DEFAULT_TIMING,
    progress: bool = False,
) -> HomeSlotTable:
    """The table of the home market `home`, cut from hour `first_hour` of `prints`."""
    assert builder.home_rule is not None, "a home table needs a home observation"
    battery = HomeBattery(builder.battery, builder.home_rule, builder.cadence)
    planner = HomePlanner(battery)
    n_steps, levels = len(home), planner.levels_kwh
    inputs = step_inputs(prints, home, first_hour, history_net_kwh, timing)
    width = builder.spec.length - HINT_SIZE
    shared = np.empty((n_steps, width), dtype=np.float32)
    hints = np.empty((n_steps, len(levels), HINT_SIZE), dtype=np.float32)
    next_states = np.empty((n_steps, len(levels), len(Action)), dtype=np.int16)
    rewards = np.empty((n_steps, len(levels), len(Action)))
    prices = home.billed_cents_per_kwh
    for i in tqdm(range(n_steps), disable=not progress, desc="home table", unit="step"):
        view, known = inputs(i)
        rows = builder.build_levels(view, levels, known)
        shared[i], hints[i] = rows[0, :width], rows[:, width:]
        tables = planner.tables(float(home.net_kwh[i]))
        before = float(prices[i - 1]) if i else home.previous_price_cents_per_kwh
        next_states[i] = tables.next_state
        rewards[i] = planner.step_rewards(tables, before, float(prices[i]))
    return HomeSlotTable(
        shared,
        hints,
        next_states,
        rewards,
        levels,
        builder.battery.capacity_kwh,
        battery.initial_units,
    )


def home_policy_decide(
    builder: SlotObservationBuilder,
    forward: QForward,
    prints: IntraHourMarket,
    home: HomeMarket,
    first_hour: int,
    history_net_kwh: NDArray[np.float64],
    timing: SlotTiming = DEFAULT_TIMING,
) -> StepDecideFn:
    """A home policy as a step rule for `home_rollout` (the offline twin of the daemon: a
    step whose prints are stale, whose hour has no day-ahead price or which knows less than
    the last hour of metered load idles, as the daemon's guardrails make it)."""
    inputs = step_inputs(prints, home, first_hour, history_net_kwh, timing)

    def decide(step: int, charge_kwh: float) -> Action:
        view, known = inputs(step)
        day_ahead = view.market.day_ahead_at(view.hour, 1)
        no_day_ahead = day_ahead is None or not np.isfinite(day_ahead[0])
        if view.prints_stale() or no_day_ahead or len(known) < HOME_STEPS:
            return Action.IDLE  # the daemon's guardrails (core/slot_decision.py)
        row = builder.build_levels(view, np.array([charge_kwh]), known)
        return Action(int(np.argmax(forward(row)[0])))

    return decide
