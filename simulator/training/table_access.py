"""How the fast trainer reads a table: dense (every row built) or step-built (rows on demand).

The hourly and 5-minute arbitrage tables hold every (step, level) row: a paper battery has 6
hourly or 66 slot levels. The battery behind the meter has 1,621 (home.py's 1/120 kWh units)
and a command's next level depends on each step's net load, so its table (`StepTable`,
simulator/training/home_table.py) keeps per step only what every level shares, the plan hint
and the transitions of every level, and builds the rows a batch asks for. `TableAccess` gives
`fast_dqn.train_dqn` one way to read both: the dense path is the indexing it always did (bit
for bit: the bundled models retrain to the same weights), the step-built one asks the table.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Forward", "GreedyOne", "StepTable", "TableAccess"]


class Forward(Protocol):
    """A Q-network's batched forward pass."""

    def forward(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        """Q-values, one row per observation."""
        ...


@runtime_checkable
class StepTable(Protocol):
    """A table whose rows are built on demand, with transitions that change every step."""

    @property
    def n_steps(self) -> int:
        """Decisions in the episode."""
        ...

    @property
    def n_levels(self) -> int:
        """Charge levels of every step."""
        ...

    @property
    def initial_state(self) -> int:
        """Level index of the start of an episode."""
        ...

    @property
    def rewards_cents(self) -> NDArray[Any]:
        """rewards_cents[i, s, a]: the step reward of action a at level s in step i."""
        ...

    @property
    def next_states(self) -> NDArray[Any]:
        """next_states[i, s, a]: the level after action a at level s in step i."""
        ...

    def observe(self, steps: NDArray[np.int64], states: NDArray[np.int64]) -> NDArray[np.float32]:
        """The observation rows of those (step, level) pairs."""
        ...

    def greedy_reward(self, mlp: Forward) -> float:
        """The reward of following the network's greedy action from the initial level."""
        ...


class TableAccess:
    """`observe`, `following` and the greedy evaluation of a dense or a step-built table."""

    def __init__(self, table: Any) -> None:
        self.table = table
        self.step_built = isinstance(table, StepTable)
        if self.step_built:
            self.n_steps, self.n_levels = table.n_steps, table.n_levels
        else:
            rows = table.rows
            self.n_steps, self.n_levels = rows.shape[:2]
            self.rows = rows.reshape(-1, rows.shape[-1])

    def observe(self, steps: NDArray[np.int64], states: NDArray[np.int64]) -> NDArray[np.float32]:
        """Rows of (step, level) pairs."""
        if self.step_built:
            return np.asarray(self.table.observe(steps, states))
        return np.asarray(self.rows[steps * self.n_levels + states])

    def following(self, step: int, state: int, action: int) -> int:
        """The level after `action` at `state` in `step`."""
        if self.step_built:
            return int(self.table.next_states[step, state, action])
        return int(self.table.planner.next_state[state, action])

    def next_states(
        self, steps: NDArray[np.int64], states: NDArray[np.int64], actions: NDArray[np.int64]
    ) -> NDArray[np.int64]:
        """`following` of many triples."""
        if self.step_built:
            return np.asarray(self.table.next_states[steps, states, actions], dtype=np.int64)
        return np.asarray(self.table.planner.next_state[states, actions])


class GreedyOne:
    """The behaviour policy's greedy action of a step-built table: one row, one forward (the
    dense path batches a block of steps at every level instead, which 1,621 levels make slow)."""

    def __init__(self, mlp: Forward, access: TableAccess) -> None:
        self.mlp = mlp
        self.access = access

    def invalidate(self) -> None:
        """Nothing is cached."""

    def action(self, hour: int, state: int) -> int:
        """argmax Q of the row at (step, level)."""
        row = self.access.observe(np.array([hour]), np.array([state]))
        return int(self.mlp.forward(row).argmax(axis=1)[0])
