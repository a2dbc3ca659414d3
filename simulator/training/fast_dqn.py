"""Fast DQN over an observation table — SB3's DQN algorithm with its per-step overhead removed.

Reads top to bottom like CleanRL's dqn.py. Same algorithm and defaults as SB3's `DQN` (the
paper protocol): linear epsilon schedule (1 → 0.05 over the first 10 %), random actions for
the first `learning_starts` steps, one gradient step of batch 32 every 4 environment steps,
Huber loss, Adam, gradient-norm clip 10, hard target update every 10,000 steps. What makes it
fast, with the same number of environment steps and gradient updates:

- the environment is a table lookup (`observation_table`): no observation is built per step;
- the replay buffer stores (hour, level) indices, not observations;
- the greedy action is read from one batched forward pass per block of `train_freq` steps (the
  network does not change inside a block, so this equals a forward pass per step);
- the greedy evaluation is one batched forward pass over the whole validation table;
- the network's forward, backward and Adam run in float32 numpy (`numpy_mlp`, tested equal to
  torch), because at batch 32 a torch step is mostly per-operation overhead.

Training starts from the initial weights of an SB3 `DQN` built for the env and the best weights
are written back into it, so the result is an ordinary SB3 `policy.zip` that `Sb3DqnPolicy`
loads. Options beyond the paper:
Double DQN targets, n-step returns, other target intervals, exploration and network sizes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from controller.core.optimum import Planner
from controller.core.profiles import DqnSettings
from simulator.training.numpy_mlp import Adam, NumpyMlp, clip_grad_norm
from simulator.training.table_access import GreedyOne, StepTable, TableAccess

__all__ = ["BatchedQ", "EvalPoint", "TrainingTable", "greedy_actions", "train_dqn"]


@dataclass
class EvalPoint:
    """One greedy evaluation on the validation table."""

    step: int
    reward_cents: float
    elapsed_s: float


class _Replay:
    """Transitions as table indices: (hour, level) -> action, n-step return -> (hour', level')."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.hour = np.zeros(size, dtype=np.int64)
        self.state = np.zeros(size, dtype=np.int64)
        self.action = np.zeros(size, dtype=np.int64)
        self.reward = np.zeros(size, dtype=np.float32)
        self.next_hour = np.zeros(size, dtype=np.int64)
        self.next_state = np.zeros(size, dtype=np.int64)
        self.discount = np.zeros(size, dtype=np.float32)  # gamma^n, 0 when the episode ended
        self.count = 0

    def add(self, *values: float) -> None:
        slot = self.count % self.size
        columns: tuple[NDArray[Any], ...] = (
            self.hour,
            self.state,
            self.action,
            self.reward,
            self.next_hour,
            self.next_state,
            self.discount,
        )
        for column, value in zip(columns, values, strict=True):
            column[slot] = value
        self.count += 1

    def sample(self, rng: np.random.Generator, batch: int) -> NDArray[np.int64]:
        return rng.integers(0, min(self.count, self.size), size=batch)

    def batch(
        self, rng: np.random.Generator, settings: DqnSettings, table: TrainingTable, seen: int
    ) -> _Batch:
        """A uniform sample of the stored transitions."""
        index = self.sample(rng, settings.batch_size)
        return _Batch(
            self.hour[index],
            self.state[index],
            self.action[index],
            self.reward[index],
            self.next_hour[index],
            self.next_state[index],
            self.discount[index],
        )


@dataclass(frozen=True)
class _Batch:
    """Transitions for one gradient step, as table indices."""

    hour: NDArray[np.int64]
    state: NDArray[np.int64]
    action: NDArray[np.int64]
    reward: NDArray[np.float32]
    next_hour: NDArray[np.int64]
    next_state: NDArray[np.int64]
    discount: NDArray[np.float32]


def _every_level(
    rng: np.random.Generator, settings: DqnSettings, table: TrainingTable, seen: int
) -> _Batch:
    """`replay_every_level`: uniform (slot ≤ the latest visited, level, action) triples, each
    with its exact 1-step transition from the table (the episode's last slot ends it)."""
    n_hours, n_levels = table.rows.shape[:2]
    size = settings.batch_size
    hour = rng.integers(0, seen + 1, size=size)
    state = rng.integers(0, n_levels, size=size)
    action = rng.integers(0, 3, size=size)
    reward = table.rewards_cents[hour, state, action].astype(np.float32)
    discount = np.where(hour + 1 >= n_hours, 0.0, settings.gamma).astype(np.float32)
    following = table.planner.next_state[state, action]
    return _Batch(
        hour, state, action, reward, np.minimum(hour + 1, n_hours - 1), following, discount
    )


class _GreedyBlocks:
    """Greedy actions for the next `train_freq` hours from one batched forward pass.

    The network is fixed until the next gradient step, so this equals a forward per step.
    """

    def __init__(
        self, mlp: NumpyMlp, rows: NDArray[np.float32], n_hours: int, n_levels: int, size: int
    ) -> None:
        self.mlp = mlp
        self.rows = rows
        self.n_hours = n_hours
        self.n_levels = n_levels
        self.size = size
        self.start = -1
        self.actions: NDArray[np.int64] = np.zeros((0, n_levels), dtype=np.int64)

    def invalidate(self) -> None:
        self.start = -1

    def action(self, hour: int, state: int) -> int:
        if not self.start <= hour < self.start + len(self.actions):
            self.start = hour
            end = min(self.n_hours, hour + self.size)
            q = self.mlp.forward(self.rows[hour * self.n_levels : end * self.n_levels])
            self.actions = q.argmax(axis=1).reshape(-1, self.n_levels)
        return int(self.actions[hour - self.start, state])


class TrainingTable(Protocol):
    """What the trainer reads: an `ObservationTable` (hours) or a `SlotTable` (5-minute slots).

    Row i of `rows`/`rewards_cents` is the i-th decision of the episode at every reachable
    level; `planner.next_state` moves between levels."""

    @property
    def rows(self) -> NDArray[np.float32]:
        """rows[i, s]: the observation of decision i at level s."""
        ...

    @property
    def rewards_cents(self) -> NDArray[np.float64]:
        """rewards_cents[i, s, a]: the step reward of action a at level s."""
        ...

    @property
    def planner(self) -> Planner:
        """The levels and their transitions."""
        ...

    @property
    def initial_state(self) -> int:
        """Level index of the start of an episode."""
        ...

    def greedy_states(self, actions: NDArray[np.int64]) -> tuple[NDArray[np.int64], float]:
        """Follow an action table from the initial level: actions taken, total reward."""
        ...


class BatchedQ(Protocol):
    """A Q-network evaluated on many rows at once: the trainer's numpy copy, or a loaded bundle
    (`Sb3DqnPolicy`, the daemon's own forward pass)."""

    def forward(self, rows: NDArray[np.float32]) -> NDArray[np.float32]:
        """Q-values, one row per observation."""
        ...


def greedy_actions(mlp: BatchedQ, table: TrainingTable) -> NDArray[np.int64]:
    """argmax-Q action for every (hour, level) of a table in one batched forward pass."""
    q = mlp.forward(table.rows.reshape(-1, table.rows.shape[-1]))
    return np.asarray(q.argmax(axis=1).reshape(table.rows.shape[:2]), dtype=np.int64)


def train_dqn(
    model: Any,
    train_table: TrainingTable | StepTable,
    validation_table: TrainingTable | StepTable,
    settings: DqnSettings,
    steps: int,
    eval_every: int,
    seed: int,
    on_step: Callable[[int], None] | None = None,
) -> tuple[NDArray[np.float32], list[EvalPoint]]:
    """Train from `model.q_net`'s initial weights; returns the best validation weights (a flat
    vector for `NumpyMlp.store_torch`) and the curve."""
    rng = np.random.default_rng(seed)
    online = NumpyMlp.from_torch(model.q_net)
    target_flat = online.flat.copy()
    adam = Adam(online.flat, settings.learning_rate)
    access = TableAccess(train_table)
    n_hours = access.n_steps
    rewards = train_table.rewards_cents
    replay = _Replay(min(settings.buffer_size, steps))
    pending: list[tuple[int, int, int, float]] = []  # the last n steps, for n-step returns
    best: tuple[float, NDArray[np.float32]] = (float("-inf"), online.flat.copy())
    curve: list[EvalPoint] = []
    started = time.monotonic()
    hour, state, seen = 0, train_table.initial_state, 0  # seen: the latest slot visited
    greedy = _behaviour_greedy(online, access, settings)
    explore_steps = settings.exploration_fraction * steps

    def evaluate(step: int) -> None:
        nonlocal best
        reward = _greedy_reward(online, validation_table)
        curve.append(EvalPoint(step, reward, time.monotonic() - started))
        if reward > best[0]:
            best = (reward, online.flat.copy())

    evaluate(0)  # the untrained network is a candidate too (the planner, for hint profiles)
    for step in range(1, steps + 1):
        action = _behaviour_action(step, hour, state, rng, settings, greedy, explore_steps)
        following = access.following(hour, state, action)
        done = hour + 1 >= n_hours
        pending.append((hour, state, action, float(rewards[hour, state, action])))
        if len(pending) == settings.n_step or done:
            _flush(replay, pending, settings, hour + 1, following, done)
        hour, state = (0, train_table.initial_state) if done else (hour + 1, following)
        seen = max(seen, hour)
        if step > settings.learning_starts and step % settings.train_freq == 0:
            greedy.invalidate()  # the network changes: greedy actions must be recomputed
            batch = _every_level if settings.replay_every_level else replay.batch
            for _ in range(settings.gradient_steps):
                sample = batch(rng, settings, train_table, seen)  # type: ignore[arg-type]
                _gradient_step(online, target_flat, adam, access, sample, settings)
        if done:
            greedy.invalidate()
        if step % settings.target_update_interval == 0:
            target_flat[...] = online.flat
        if step % eval_every == 0 or step == steps:
            evaluate(step)
        if on_step is not None:
            on_step(step)
    return best[1], curve


def _behaviour_greedy(
    online: NumpyMlp, access: TableAccess, settings: DqnSettings
) -> _GreedyBlocks | GreedyOne:
    """Where the behaviour policy's greedy actions come from (table_access.py says why)."""
    if not access.step_built:
        return _GreedyBlocks(
            online, access.rows, access.n_steps, access.n_levels, settings.train_freq
        )
    if settings.replay_every_level:
        raise ValueError("replay_every_level reads dense tables; a home table builds rows")
    return GreedyOne(online, access)


def _greedy_reward(online: NumpyMlp, table: TrainingTable | StepTable) -> float:
    """The validation reward of the network's greedy policy."""
    if isinstance(table, StepTable):
        return table.greedy_reward(online)
    return table.greedy_states(greedy_actions(online, table))[1]


def _behaviour_action(
    step: int,
    hour: int,
    state: int,
    rng: np.random.Generator,
    settings: DqnSettings,
    greedy: _GreedyBlocks | GreedyOne,
    explore_steps: float,
) -> int:
    """SB3's epsilon-greedy: random before `learning_starts`, then a linear schedule (the same
    random draws in the same order, so a seed gives the same run)."""
    eps_span = settings.exploration_final_eps - settings.exploration_initial_eps
    eps = settings.exploration_initial_eps + min(1.0, (step - 1) / explore_steps) * eps_span
    if step <= settings.learning_starts or rng.random() < eps:
        return int(rng.integers(0, 3))
    return greedy.action(hour, state)


def _flush(
    replay: _Replay,
    pending: list[tuple[int, int, int, float]],
    settings: DqnSettings,
    next_hour: int,
    next_state: int,
    done: bool,
) -> None:
    """Turn the oldest pending step into an n-step transition (all of them at episode end)."""
    while pending:
        ret = 0.0
        for k, (_, _, _, reward) in enumerate(pending):
            ret += settings.gamma**k * reward
        hour, state, action, _ = pending[0]
        discount = 0.0 if done else settings.gamma ** len(pending)
        replay.add(hour, state, action, ret, next_hour, next_state, discount)
        pending.pop(0)
        if not done:
            return


def _gradient_step(
    online: NumpyMlp,
    target_flat: NDArray[np.float32],
    adam: Adam,
    access: TableAccess,
    batch: _Batch,
    settings: DqnSettings,
) -> None:
    """SB3's DQN.train for one batch: TD target, Huber loss, norm clip, Adam."""
    observations = access.observe(batch.hour, batch.state)
    next_hour = np.minimum(batch.next_hour, access.n_steps - 1)
    next_rows = access.observe(next_hour, batch.next_state)
    next_q = online.forward(next_rows, target_flat)
    if settings.double_dqn:
        chosen = online.forward(next_rows).argmax(axis=1)
        next_value = next_q[np.arange(len(chosen)), chosen]
    else:
        next_value = next_q.max(axis=1)
    target = batch.reward + batch.discount * next_value
    _, grad = online.loss_gradient(observations, batch.action, target.astype(np.float32))
    clip_grad_norm(grad, settings.max_grad_norm)
    adam.step(grad)
