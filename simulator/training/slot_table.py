"""Every 5-minute observation of a period at every reachable slot level, built once.

The slot counterpart of `controller/core/observation_table.py`: row i is the i-th slot of hours
[first_hour, last_hour), each at the 66 reachable slot levels of the paper battery (835 for the
lossy one), built by `SlotObservationBuilder.build_levels` — the daemon's builder — through a
`SlotView` with the timing model's latency. Rewards are `Planner.step_rewards` of the slot
battery with every slot priced at its hour's billed mean, so a greedy walk through the table
scores exactly what `intra_hour.slot_rollout` scores (a test checks it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from controller.core.actions import Action
from controller.core.intra_hour import IntraHourMarket, SlotDecideFn, SlotView, slot_prices
from controller.core.observation_table import greedy_walk
from controller.core.optimum import Planner
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.slots import DEFAULT_TIMING, SlotTiming

__all__ = ["QForward", "SlotTable", "build_slot_table", "slot_policy_decide"]


@dataclass(frozen=True)
class SlotTable:
    """rows[i, s]: the observation of step i (from `first_hour`'s first step) at level s."""

    market: IntraHourMarket
    first_hour: int
    last_hour: int
    planner: Planner
    rows: NDArray[np.float32]
    rewards_cents: NDArray[np.float64]

    @property
    def initial_state(self) -> int:
        """Level index of the battery's initial charge."""
        return self.planner.state_of(self.planner.spec.initial_charge_kwh)

    def greedy_states(self, actions: NDArray[np.int64]) -> tuple[NDArray[np.int64], float]:
        """Follow a greedy action table [slot, level] from the initial charge: actions, reward."""
        return greedy_walk(self.planner, self.rewards_cents, actions)


def build_slot_table(
    builder: SlotObservationBuilder,
    market: IntraHourMarket,
    first_hour: int,
    last_hour: int,
    timing: SlotTiming = DEFAULT_TIMING,
    progress: bool = False,
) -> SlotTable:
    """The table of hours [first_hour, last_hour) of `market`."""
    planner, cadence = builder.nowcast.planner, builder.cadence
    per_hour = cadence.steps_per_hour
    n_slots = (last_hour - first_hour) * per_hour
    n_levels = len(planner.levels_kwh)
    rows = np.empty((n_slots, n_levels, builder.spec.length), dtype=np.float32)
    rewards = np.empty((n_slots, n_levels, len(Action)))
    prices = slot_prices(market.billed_cents_per_kwh[first_hour - 1 : last_hour], cadence)
    hours = tqdm(range(first_hour, last_hour), disable=not progress, desc="slot table", unit="h")
    for hour in hours:
        for step, position in enumerate(cadence.print_positions()):
            i = (hour - first_hour) * per_hour + step
            rows[i] = builder.build_levels(SlotView(market, hour, position, timing.latency_prints))
            rewards[i] = planner.step_rewards(
                float(prices[i + per_hour - 1]), float(prices[i + per_hour])
            )
    return SlotTable(market, first_hour, last_hour, planner, rows, rewards)


QForward = Callable[[NDArray[np.float32]], NDArray[np.float32]]


def slot_policy_decide(builder: SlotObservationBuilder, forward: QForward) -> SlotDecideFn:
    """A `SlotDecideFn` asking a Q-network about each slot (the offline twin of the daemon:
    a slot whose prints are stale idles, as the daemon's guardrail makes it)."""

    def decide(view: SlotView, charge_kwh: float) -> Action:
        if view.prints_stale():
            return Action.IDLE
        row = builder.build_levels(view, np.array([charge_kwh]))
        return Action(int(np.argmax(forward(row)[0])))

    return decide
