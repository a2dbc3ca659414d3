"""`sdp_mpc`: the exact stochastic DP on the deviation model (core/deviation_model.py), per slot.

Why: `nowcast_mpc` plans on one price per future hour, so it never holds charge back for a
spike that *may* come. This plans on the chain of prints around the day-ahead prices, so the
value of waiting for a possible spike is in its numbers.

The DP's state at a slot's decision is (charge level, e = the chain's state after the newest
published print, σ = the sum of the current hour's published deviations). Every move in hour h
is paid at that hour's billed mean, so a move's expected cash is −energy × E[p_h | e, σ] with
E[p_h] = DA_h + (σ + E[the hour's unseen deviations | e]) / 12 — no hour-start price is needed
in the state. Between two slots one print becomes known (the one the timing model's latency
releases): it moves e, and adds to σ when it belongs to the next slot's hour. Backward
induction runs over every slot of the published day-ahead run (the horizon `nowcast_mpc`
uses), with the stored energy at its end valued at the last day-ahead price; e and σ live on
grids and are interpolated. One solve covers every later slot of the same run, so it is
cached until the run changes (a day's new prices); a decision is one look-up.

The buckets of the chain's hours come from the model (core/deviation_buckets.py): the clock's,
or the day-ahead price's tercile, which the solve reads off the run it plans on.

Why the expectation is a matrix: the print published between two slots moves (e, σ) to a
point between grid nodes, so E[V'] is a fixed linear map of V' per bucket — Σ_bin P(bin | e)
× the interpolation weights — built once per planner (`_kernels`) and applied to every level
at once with one matrix product per slot. That keeps the DP exact at the lossy battery's 835
slot levels (66 for the paper battery) within a few seconds a solve. Each slot's expectation
is kept, so a decision adds its rewards and interpolates: no arithmetic over the table.

The 5-minute cadence only. A solve holds one (levels, 16, 17) table per slot of the run:
about 53 MB for the paper battery over the longest run (31 hours), 0.68 GB for the lossy one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.battery import BatterySpec
from controller.core.cadence import PRINT_S, PRINTS_PER_HOUR
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.deviation_model import DeviationModel
from controller.core.forecasts import known_day_ahead_run
from controller.core.intra_hour import SlotDecideFn, SlotView
from controller.core.slots import SlotBattery
from controller.core.timestamps import HOUR_S

__all__ = ["SIGMA_GRID_CENTS", "SdpPlanner", "SdpSolve", "SlotMoves", "sdp_mpc"]

SIGMA_GRID_CENTS = np.array(
    [-300, -120, -50, -20, -8, -3, -1, 0, 1, 3, 8, 20, 50, 120, 300, 700, 1200], dtype=np.float64
)
"""Grid of σ, the sum of an hour's published deviations (¢/kWh): 0 exact, fine near it."""
_ZERO = int(np.flatnonzero(SIGMA_GRID_CENTS == 0)[0])
_Levels = int | slice | NDArray[np.int64]
"""Which levels' rows: one (a decision), all (the solve, a training table), or some."""
_Moves = _Levels | tuple[slice, int]
"""Which (level, action) moves: a level's actions (`_Levels`), or one action of every level."""


def _interp(
    grid: NDArray[np.float64], values: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(i, w) per value: w of grid point i and 1 − w of i + 1 (clipped to the grid)."""
    clipped = np.clip(values, grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, clipped, side="right") - 1, 0, grid.size - 2)
    span = grid[i + 1] - grid[i]
    return i, (grid[i + 1] - clipped) / span


def _interp_matrix(grid: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    """M[p, b, q]: the weight of grid point q in `values[p, b]` interpolated on the grid (two
    non-zeros per (p, b), summing to 1)."""
    i, w = _interp(grid, values)
    points, bins = np.indices(values.shape)
    weights = np.zeros((*values.shape, grid.size))
    np.add.at(weights, (points, bins, i), w)
    np.add.at(weights, (points, bins, i + 1), 1 - w)
    return weights


@dataclass(frozen=True)
class SdpSolve:
    """One backward induction: what every later slot of the same day-ahead run decides on."""

    start_slot_utc: int
    prices_cents: tuple[float, ...]
    """The day-ahead run the solve planned on, from `start_slot_utc`'s hour."""
    buckets: tuple[int, ...]
    """The model's bucket of the hour before the run (first) and of each hour of the run."""
    continuation: list[NDArray[np.float64]]
    """Per slot from the start on: the expected value after its move, E[V of the next slot |
    (level', e, σ)] over the print published in between (at the run's last slot the end's
    value), shape (levels, grid, σ grid) — what the slot's decision takes its max over."""
    nets_kwh: tuple[float, ...] = ()
    """Per slot from the start on, the home's forecast net load the solve planned on (a home
    planner's, core/home_sdp.py; empty for the arbitrage battery)."""


@dataclass(frozen=True)
class SlotMoves:
    """Every (level, action) of one slot: the next level, the energy drawn from the grid (kWh,
    negative: sold) and the cycle cost (cents)."""

    next_state: NDArray[np.int64]
    grid_kwh: NDArray[np.float64]
    cycle_cents: NDArray[np.float64]


class SdpPlanner:
    """The stochastic DP of one battery on one deviation model (see the module docstring)."""

    def __init__(self, spec: BatterySpec, model: DeviationModel, latency_prints: int) -> None:
        self.spec = spec
        self.model = model
        self.latency = latency_prints
        self.planner = SlotBattery(spec).planner()
        levels = self.planner.levels_kwh
        after = levels[self.planner.next_state]
        self.levels_kwh = levels
        """The battery's levels (kWh) the DP runs over."""
        self._fixed = SlotMoves(
            self.planner.next_state,
            after - levels[:, None] - self.planner.loss_kwh,
            self.planner.cycle_cents,
        )
        self._into, self._restart = self._kernels()
        self._moves = model.grid_transitions()
        self._unseen: dict[tuple[int, int, int], NDArray[np.float64]] = {}
        self._cache: SdpSolve | None = None
        self.solves = 0
        """How many backward inductions ran (one per day-ahead run; a benchmark counts them)."""

    # -- the timing of prints ----------------------------------------------------------------
    def _newest_known(self, position: int) -> int:
        """Index of the newest published print at the decision of the slot at `position`,
        counted from the hour's first print (negative: one of the hour before)."""
        return position - self.latency - 1

    def _published_next(
        self, buckets: tuple[int, ...], hour: int, position: int
    ) -> tuple[int, bool]:
        """The print published between the slot at `position` of the run's hour `hour` and the
        next slot: its bucket (its billing hour's, from the run's `buckets`) and whether it
        adds to the next slot's σ (it belongs to the next slot's hour; else σ restarts
        there)."""
        nxt_hour, nxt_position = divmod(position + 1, PRINTS_PER_HOUR)
        into = self._newest_known(nxt_position) >= 0
        return buckets[hour + nxt_hour + (1 if into else 0)], into

    def _unseen_means(
        self, buckets: tuple[int, ...], hour: int, position: int
    ) -> NDArray[np.float64]:
        """E[the sum of the hour's deviations not yet published | e at each grid point]."""
        key = (buckets[hour], buckets[hour + 1], position)
        if key not in self._unseen:
            before, this, _ = key
            belief = np.eye(self.model.state_grid.size)
            total = np.zeros(self.model.state_grid.size)
            for k in range(self._newest_known(position) + 1, PRINTS_PER_HOUR):
                bucket = this if k >= 0 else before
                if k >= 0:  # a print of this hour: part of its billed mean
                    total += belief @ (self.model.transitions[bucket] @ self.model.bin_values_cents)
                belief = belief @ self._moves[bucket]
            self._unseen[key] = total
        return self._unseen[key]

    # -- the backward induction --------------------------------------------------------------
    def _kernels(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The expectation over the next print as matrices, per bucket: `into`, shape
        (buckets, e·σ, e'·σ'), when the print adds to σ; `restart`, (buckets, e, e'), when σ
        restarts at 0. Each is Σ_bin P(bin | e) × the interpolation weights of where the bin
        moves (e, σ) — the exact DP's expectation, as one matrix product per slot."""
        model = self.model
        steps = model.f(model.bin_values_cents)
        moved = model.smoothing * model.state_grid[:, None] + (1 - model.smoothing) * steps[None]
        along_e = _interp_matrix(model.state_grid, moved)  # (e, bin, e')
        sums = SIGMA_GRID_CENTS[:, None] + model.bin_values_cents[None]
        along_sigma = _interp_matrix(SIGMA_GRID_CENTS, sums)  # (σ, bin, σ')
        into = np.einsum("kgb,gbh,sbt->kgsht", model.transitions, along_e, along_sigma)
        cells = model.state_grid.size * SIGMA_GRID_CENTS.size
        into_t = into.reshape(-1, cells, cells).transpose(0, 2, 1).copy()
        restart_t = np.einsum("kgb,gbh->khg", model.transitions, along_e).copy()
        return into_t, restart_t

    def _expected_next(
        self, next_values: NDArray[np.float64], buckets: tuple[int, ...], hour: int, position: int
    ) -> NDArray[np.float64]:
        """E[V of the next slot | this slot's (level', e, σ)] over the print that becomes known
        in between (`_published_next`): one matrix product with the bucket's kernel."""
        bucket, into_sigma = self._published_next(buckets, hour, position)
        n, grid, sigmas = next_values.shape
        if into_sigma:
            flat = next_values.reshape(n, grid * sigmas) @ self._into[bucket]
            return np.asarray(flat.reshape(n, grid, sigmas))
        restarted = next_values[:, :, _ZERO] @ self._restart[bucket]  # (n, e)
        return np.asarray(np.repeat(restarted[:, :, None], sigmas, axis=2))

    def _price(self, solve: SdpSolve, hour: int, position: int) -> NDArray[np.float64]:
        """E[p_h | e, σ] per (e grid, σ grid) in the slot at `position` of the run's hour."""
        unseen = self._unseen_means(solve.buckets, hour, position)
        return np.asarray(
            solve.prices_cents[hour]
            + (SIGMA_GRID_CENTS[None, :] + unseen[:, None]) / PRINTS_PER_HOUR
        )

    def _moves_at(self, solve: SdpSolve, t: int) -> SlotMoves:
        """The (level, action) moves of the solve's slot t: the same every slot for the
        arbitrage battery (a home planner's follow the slot's net load)."""
        return self._fixed

    def _slot_nets(self, start_slot_utc: int, n_slots: int) -> tuple[float, ...]:
        """The net load a solve from `start_slot_utc` plans each slot on (none here)."""
        return ()

    def _rewards(
        self, price: NDArray[np.float64], tables: SlotMoves, moves: _Moves
    ) -> NDArray[np.float64]:
        """Expected cash of the given (level, action) moves at the slot's `price`, per (e grid,
        σ grid): each move paid at E[p_h | e, σ]; one action of every level for the solve, a
        level's actions for a decision (the same numbers)."""
        cash = -tables.grid_kwh[moves][..., None, None] * price
        return np.asarray(cash - tables.cycle_cents[moves][..., None, None])

    def solve(
        self,
        start_slot_utc: int,
        prices_cents: NDArray[np.float64],
        previous_cents: float = float("nan"),
    ) -> SdpSolve:
        """V before every slot from `start_slot_utc` to the end of the run's last hour
        (`previous_cents`: the day-ahead price of the hour before the run, whose last prints
        are still being published; the tercile scheme's bucket of it, unknown: the middle)."""
        hour0 = start_slot_utc - start_slot_utc % HOUR_S
        first = (start_slot_utc - hour0) // PRINT_S
        n_slots = len(prices_cents) * PRINTS_PER_HOUR - first
        buckets = tuple(
            self.model.bucket(hour0 + h * HOUR_S, float(p))
            for h, p in enumerate([previous_cents, *prices_cents], start=-1)
        )
        shape = (len(self.levels_kwh), self.model.state_grid.size, SIGMA_GRID_CENTS.size)
        value = np.broadcast_to(
            self.levels_kwh[:, None, None] * float(prices_cents[-1]), shape
        ).copy()
        solve = SdpSolve(
            start_slot_utc,
            tuple(float(p) for p in prices_cents),
            buckets,
            [value] * n_slots,
            self._slot_nets(start_slot_utc, n_slots),
        )
        for t in range(n_slots - 1, -1, -1):
            hour, position = divmod(first + t, PRINTS_PER_HOUR)
            expected = value
            if t + 1 < n_slots:  # the print published before the next slot's decision
                expected = self._expected_next(value, buckets, hour, position)
            solve.continuation[t] = expected
            price = self._price(solve, hour, position)
            tables = self._moves_at(solve, t)
            for action in range(tables.next_state.shape[1]):  # V = the best action's
                move = (slice(None), action)
                q = self._rewards(price, tables, move) + expected[tables.next_state[move]]
                value = q if action == 0 else np.maximum(value, q)
        return solve

    # -- a decision --------------------------------------------------------------------------
    def _solve_for(
        self, slot_utc: int, run: NDArray[np.float64], previous_cents: float
    ) -> tuple[SdpSolve, int]:
        """The cached solve when it planned on this run (same prices from this hour on, same
        end), else a new one from this slot; and the slot's offset in it."""
        hour = slot_utc - slot_utc % HOUR_S
        cached = self._cache
        if cached is not None and cached.start_slot_utc <= slot_utc:
            start_hour = cached.start_slot_utc - cached.start_slot_utc % HOUR_S
            skip = (hour - start_hour) // HOUR_S
            if cached.prices_cents[skip:] == tuple(float(p) for p in run):
                return cached, (slot_utc - cached.start_slot_utc) // PRINT_S
        self._cache = None  # the old solve's tables go before the new ones are built
        self._cache = self.solve(slot_utc, run, previous_cents)
        self.solves += 1
        return self._cache, 0

    def q_values(self, view: SlotView, charge_kwh: float) -> NDArray[np.float64]:
        """Expected value of each action for this slot from `charge_kwh` (nearest level)."""
        return self._q(view, self._level_of(charge_kwh))

    def _level_of(self, charge_kwh: float) -> int:
        """The DP level of a charge: the nearest."""
        return int(np.argmin(np.abs(self.levels_kwh - charge_kwh)))

    def q_table(
        self, view: SlotView, levels: NDArray[np.int64] | None = None
    ) -> NDArray[np.float64]:
        """Q of each action at the given slot levels (default: every level of the planner),
        shape (levels, actions): the plan hint of a `da5-sdp` observation
        (core/slot_observation.py). Row s equals `q_values(view, levels_kwh[s])`."""
        return self._q(view, slice(None) if levels is None else np.asarray(levels))

    def _q(self, view: SlotView, levels: _Levels) -> NDArray[np.float64]:
        """The slot's Q rows at the given level(s), on the cached solve of the view's run."""
        hour_start = view.market.hour_start_utc(view.hour)
        window = view.market.day_ahead_at(view.hour, WINDOW_HOURS)
        run = known_day_ahead_run(window) if window is not None else np.empty(0)
        if run.size == 0:
            raise ValueError("sdp_mpc needs the day-ahead price of the decided hour")
        if view.latency_prints != self.latency:
            raise ValueError(
                f"this planner models {self.latency} print(s) of latency, the view "
                f"{view.latency_prints}"
            )
        slot_utc = hour_start + view.slot * PRINT_S
        previous = view.market.day_ahead_at(view.hour - 1, 1)
        previous_cents = float(previous[0]) if previous is not None else float("nan")
        solve, offset = self._solve_for(slot_utc, run, previous_cents)
        state, sigma = self._information(view)
        return self._q_at(solve, offset, levels, state, sigma)

    def _q_at(
        self, solve: SdpSolve, offset: int, levels: _Levels, state: float, sigma: float
    ) -> NDArray[np.float64]:
        """Q of each action at (level(s), e, σ) in the solve's slot `offset`: the slot's rows
        of the table, interpolated — the same numbers `solve` computes for the whole table,
        for these levels only."""
        first = solve.start_slot_utc % HOUR_S // PRINT_S  # the solve's first slot's position
        hour, position = divmod(first + offset, PRINTS_PER_HOUR)
        tables = self._moves_at(solve, offset)
        nxt = solve.continuation[offset][tables.next_state[levels]]  # (..., A, G, S)
        rows = self._rewards(self._price(solve, hour, position), tables, levels) + nxt
        i, w = self.model.grid_weights(state)
        (j,), (v,) = _interp(SIGMA_GRID_CENTS, np.array([sigma]))
        along_e = w * rows[..., i, :] + (1 - w) * rows[..., i + 1, :]
        return np.asarray(v * along_e[..., j] + (1 - v) * along_e[..., j + 1])

    def _information(self, view: SlotView) -> tuple[float, float]:
        """(e after the newest published print, σ of the decided hour) from the view: the
        chain run over the published prints of the two hours before and this one."""
        state, sigma = 0.0, 0.0
        for hour in (view.hour - 2, view.hour - 1, view.hour):
            day_ahead = view.market.day_ahead_at(hour, 1)
            price = float(day_ahead[0]) if day_ahead is not None else float("nan")
            for x in view.known_prints(hour) - price:
                state = self.model.state_after(state, float(x))
                if hour == view.hour and np.isfinite(x):
                    sigma += float(x)
        return state, sigma


def sdp_mpc(spec: BatterySpec, model: DeviationModel, latency_prints: int = 1) -> SlotDecideFn:
    """Re-decide every 5-minute slot on the stochastic DP (one solve per day-ahead run)."""
    planner = SdpPlanner(spec, model, latency_prints)

    def decide(view: SlotView, charge_kwh: float) -> Action:
        return Action(int(np.argmax(planner.q_values(view, charge_kwh))))

    return decide
