"""A fitted model of ComEd's real-time deviation from the day-ahead price, print by print.

Why: a planner that knows only the expected price never holds charge back for a spike that
*may* come; a model of how prints wander around the day-ahead price lets a stochastic DP value
that option, and lets a learner practise on simulated years instead of twenty real days.

The model (fitted by counting, on training days only):
- the deviation of a print is x = print − the day-ahead price of its billing hour (¢/kWh);
- the state after a print is e = λ·e_prev + (1 − λ)·f(x), f = asinh (or the identity), on a
  16-point grid of its training quantiles, counted softly (linear weights on the two nearest
  grid points);
- the next print falls in one of 19 fixed deviation bins (`BIN_EDGES_CENTS`), each valued at
  its training mean;
- P(bin | e) is counted per *bucket* of the next print's billing hour: three Chicago hour-of-day
  groups (22–7, 7–12 with 20–22, 12–20); each bucket is shrunk toward the pooled chain
  (Dirichlet weight `BUCKET_PRIOR`), the pooled chain toward the marginal (`POOLED_PRIOR`), and
  the marginal carries `MARGINAL_PRIOR` of every bin.

Everything is plain arrays (`as_arrays` / `from_arrays`), so a bundle can carry it without
pickle. `sample_prints` draws 5-minute prints for given day-ahead prices.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from controller.core.intra_hour import IntraHourMarket
from controller.core.prices import HourlyPriceSeries
from controller.core.prints import PRINTS_PER_HOUR
from controller.core.timestamps import CHICAGO, HOUR_S

__all__ = [
    "BIN_EDGES_CENTS",
    "BUCKET_PRIOR",
    "GRID_POINTS",
    "MARGINAL_PRIOR",
    "POOLED_PRIOR",
    "SMOOTHINGS",
    "TRANSFORMS",
    "DeviationModel",
    "Transform",
    "deviations",
    "fit_deviation_model",
    "hour_bucket",
    "select_deviation_model",
]

BIN_EDGES_CENTS = np.array(
    [-10, -5, -3, -2, -1.25, -0.75, -0.4, -0.15, 0.15, 0.4, 0.75, 1.25, 2, 3, 5, 10, 20, 50],
    dtype=np.float64,
)
"""The 18 edges of the 19 deviation bins (¢/kWh): fine near 0, wide in the spike tail."""
N_BINS = BIN_EDGES_CENTS.size + 1
GRID_POINTS = 16
N_BUCKETS = 3
BUCKET_PRIOR = 10.0
POOLED_PRIOR = 2.0
MARGINAL_PRIOR = 0.5
"""Pseudo-count of every bin in the marginal (a bin the training days never saw is rare, not
impossible: a test day's first 50 ¢ spike must not have probability 0)."""
Transform = Literal["asinh", "identity"]


def hour_bucket(hour_start_utc: int) -> int:
    """The bucket of a billing hour: 0 night (22–7), 1 shoulder (7–12, 20–22), 2 afternoon
    (12–20), by its Chicago wall-clock hour."""
    local = datetime.fromtimestamp(hour_start_utc, UTC).astimezone(CHICAGO).hour
    if local >= 22 or local < 7:
        return 0
    return 2 if 12 <= local < 20 else 1


def deviations(market: IntraHourMarket) -> NDArray[np.float64]:
    """Each print minus its billing hour's day-ahead price, shape (hours, 12); NaN where the
    print or the day-ahead price is missing."""
    if market.day_ahead is None:
        raise ValueError("a deviation model needs the day-ahead prices of the market's hours")
    day_ahead = _day_ahead_of_hours(market.day_ahead, market.start_utc, market.hours)
    return np.asarray(market.prints_cents_per_kwh - day_ahead[:, None])


def _day_ahead_of_hours(
    series: HourlyPriceSeries, start_utc: int, hours: int
) -> NDArray[np.float64]:
    offset = (start_utc - series.start_utc) // HOUR_S
    values = np.full(hours, np.nan)
    lo, hi = max(0, -offset), min(hours, len(series) - offset)
    if hi > lo:
        values[lo:hi] = series.prices_cents_per_kwh[offset + lo : offset + hi]
    return values


@dataclass(frozen=True)
class DeviationModel:
    """The fitted chain (see the module docstring)."""

    smoothing: float
    """λ: how much of the previous state the next one keeps."""
    transform: Transform
    state_grid: NDArray[np.float64]
    """The 16 grid points of e (training quantiles, increasing)."""
    bin_values_cents: NDArray[np.float64]
    """Each bin's training mean deviation (¢/kWh); an empty bin its midpoint."""
    transitions: NDArray[np.float64]
    """P(next bin | e at grid point), shape (buckets, 16, 19); every row sums to 1."""

    def f(self, deviation_cents: float | NDArray[np.float64]) -> NDArray[np.float64]:
        """The transform of a deviation (asinh compresses the spike tail)."""
        x = np.asarray(deviation_cents, dtype=np.float64)
        return np.asarray(np.arcsinh(x) if self.transform == "asinh" else x)

    def state_after(self, state: float, deviation_cents: float) -> float:
        """The state once a print with this deviation is known (a missing one keeps it)."""
        if not np.isfinite(deviation_cents):
            return state
        return float(self.smoothing * state + (1 - self.smoothing) * self.f(deviation_cents))

    def grid_weights(self, state: float) -> tuple[int, float]:
        """(i, w): the state is w of grid point i and 1 − w of point i + 1 (clipped)."""
        grid = self.state_grid
        clipped = min(max(state, float(grid[0])), float(grid[-1]))
        i = int(np.clip(np.searchsorted(grid, clipped, side="right") - 1, 0, grid.size - 2))
        span = float(grid[i + 1] - grid[i])
        w = 1.0 if span <= 0 else (float(grid[i + 1]) - clipped) / span
        return i, w

    def next_bin_probs(self, state: float, bucket: int) -> NDArray[np.float64]:
        """P(the next print's bin | the state), for a print of the given bucket's hour."""
        i, w = self.grid_weights(state)
        rows = self.transitions[bucket]
        return np.asarray(w * rows[i] + (1 - w) * rows[i + 1])

    def expected_deviation(self, state: float, bucket: int) -> float:
        """E[the next print's deviation | the state] (¢/kWh)."""
        return float(self.next_bin_probs(state, bucket) @ self.bin_values_cents)

    def sample_prints(
        self,
        day_ahead_cents_per_kwh: NDArray[np.float64],
        start_utc: int,
        rng: np.random.Generator,
        state: float = 0.0,
    ) -> NDArray[np.float64]:
        """Simulated prints for the hours whose day-ahead prices are given (from `start_utc`),
        shape (hours, 12): each print = its hour's day-ahead price + a drawn bin's value."""
        hours = len(day_ahead_cents_per_kwh)
        prints = np.empty((hours, PRINTS_PER_HOUR))
        for h in range(hours):
            bucket = hour_bucket(start_utc + h * HOUR_S)
            for k in range(PRINTS_PER_HOUR):
                b = int(rng.choice(N_BINS, p=self.next_bin_probs(state, bucket)))
                x = float(self.bin_values_cents[b])
                prints[h, k] = day_ahead_cents_per_kwh[h] + x
                state = self.state_after(state, x)
        return prints

    def log_likelihood(self, market: IntraHourMarket, first_hour: int, last_hour: int) -> float:
        """Mean one-step log-probability of the bins of hours [first_hour, last_hour) (the
        state runs from the market's start, so it is warm at `first_hour`)."""
        x = deviations(market)[:last_hour]
        states, buckets = self.states_before(x), _hour_buckets(market, 0, last_hour)
        logs = [
            _log(self.next_bin_probs(float(states[h, k]), buckets[h])[_bin_of(float(x[h, k]))])
            for h in range(first_hour, last_hour)
            for k in range(PRINTS_PER_HOUR)
            if np.isfinite(x[h, k])
        ]
        return sum(logs) / len(logs) if logs else float("nan")

    def grid_transitions(self) -> NDArray[np.float64]:
        """T[bucket, g, g']: where the state moves from grid point g after one print of the
        bucket's hour (the next bin drawn, the new state interpolated onto the grid)."""
        moves = np.zeros((N_BUCKETS, GRID_POINTS, GRID_POINTS))
        steps = self.f(self.bin_values_cents)
        for g, point in enumerate(self.state_grid):
            for b, step in enumerate(steps):
                i, w = self.grid_weights(
                    float(self.smoothing * point + (1 - self.smoothing) * step)
                )
                moves[:, g, i] += w * self.transitions[:, g, b]
                moves[:, g, i + 1] += (1 - w) * self.transitions[:, g, b]
        return moves

    def horizon_log_likelihood(
        self, market: IntraHourMarket, first_hour: int, last_hour: int, horizon: int = 24
    ) -> float:
        """Mean log-probability of each of the next `horizon` prints' bins, forecast from the
        state at every print of hours [first_hour, last_hour) (the state runs from the
        market's start): how well the chain forecasts the coming two hours, which is what a
        planner needs — the one-step likelihood alone prefers a chain with no memory."""
        hours = deviations(market)[:last_hour]
        states, x = self.states_before(hours).ravel(), hours.ravel()
        buckets = np.repeat(_hour_buckets(market, 0, last_hour), PRINTS_PER_HOUR)
        moves, logs = self.grid_transitions(), []
        for t in range(first_hour * PRINTS_PER_HOUR, x.size - horizon):
            i, w = self.grid_weights(float(states[t]))
            belief = np.zeros(GRID_POINTS)
            belief[i], belief[i + 1] = w, 1 - w
            for k in range(t, t + horizon):
                if np.isfinite(x[k]):
                    column = self.transitions[buckets[k], :, _bin_of(float(x[k]))]
                    logs.append(_log(float(belief @ column)))
                belief = belief @ moves[buckets[k]]
        return sum(logs) / len(logs) if logs else float("nan")

    def states_before(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """The state *before* each print of the deviations `x` (hours, 12): the chain run from
        0 over the prints before it (a missing print keeps the state)."""
        before = np.empty_like(x)
        state = 0.0
        for h in range(x.shape[0]):
            for k in range(x.shape[1]):
                before[h, k] = state
                state = self.state_after(state, float(x[h, k]))
        return before

    def as_arrays(self) -> dict[str, NDArray[np.float64]]:
        """Plain arrays (npz-ready, no pickle): the whole model."""
        return {
            "smoothing": np.array([self.smoothing]),
            "transform_asinh": np.array([1.0 if self.transform == "asinh" else 0.0]),
            "state_grid": self.state_grid,
            "bin_values_cents": self.bin_values_cents,
            "transitions": self.transitions,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[np.float64]]) -> DeviationModel:
        """The model back from `as_arrays`, checked (shapes, finite, rows summing to 1)."""
        transitions = np.asarray(arrays["transitions"], dtype=np.float64)
        grid = np.asarray(arrays["state_grid"], dtype=np.float64)
        values = np.asarray(arrays["bin_values_cents"], dtype=np.float64)
        if transitions.shape != (N_BUCKETS, GRID_POINTS, N_BINS) or grid.shape != (GRID_POINTS,):
            raise ValueError(f"deviation model arrays of shape {transitions.shape}, {grid.shape}")
        if values.shape != (N_BINS,) or not all(
            np.isfinite(a).all() for a in (transitions, grid, values)
        ):
            raise ValueError("deviation model arrays are not finite or have the wrong bins")
        if not np.allclose(transitions.sum(axis=2), 1.0) or (transitions < 0).any():
            raise ValueError("deviation model transitions are not probabilities")
        smoothing = float(np.asarray(arrays["smoothing"]).ravel()[0])
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"deviation model smoothing {smoothing} is not in [0, 1)")
        asinh = float(np.asarray(arrays["transform_asinh"]).ravel()[0]) == 1.0
        return cls(smoothing, "asinh" if asinh else "identity", grid, values, transitions)


def _bin_of(deviation_cents: float) -> int:
    return int(np.searchsorted(BIN_EDGES_CENTS, deviation_cents, side="right"))


def fit_deviation_model(
    market: IntraHourMarket,
    first_hour: int,
    last_hour: int,
    smoothing: float = 0.8,
    transform: Transform = "asinh",
) -> DeviationModel:
    """Count the chain on hours [first_hour, last_hour) of `market` — the training days only:
    nothing after `last_hour` is read."""
    if not 0.0 <= smoothing < 1.0:
        raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
    x = deviations(market)[first_hour:last_hour]
    buckets = _hour_buckets(market, first_hour, last_hour)
    seen = x[np.isfinite(x)]
    if seen.size < 10 * N_BINS:
        raise ValueError(f"{seen.size} prints are too few to fit a deviation model")
    bins = np.searchsorted(BIN_EDGES_CENTS, seen, side="right")
    values = _bin_values(seen, bins)
    probe = DeviationModel(smoothing, transform, np.zeros(GRID_POINTS), values, _uniform())
    states = probe.states_before(x)
    grid = np.quantile(states[np.isfinite(states)], np.linspace(0, 1, GRID_POINTS))
    grid = np.maximum.accumulate(grid + np.arange(GRID_POINTS) * 1e-9)  # strictly increasing
    counted = DeviationModel(smoothing, transform, grid, values, _uniform())
    counts = _soft_counts(counted, x, states, buckets)
    return DeviationModel(smoothing, transform, grid, values, _shrunk(counts))


def _uniform() -> NDArray[np.float64]:
    return np.full((N_BUCKETS, GRID_POINTS, N_BINS), 1.0 / N_BINS)


def _bin_values(seen: NDArray[np.float64], bins: NDArray[np.int64]) -> NDArray[np.float64]:
    edges = np.concatenate([[BIN_EDGES_CENTS[0] - 5], BIN_EDGES_CENTS, [BIN_EDGES_CENTS[-1] + 50]])
    midpoints = (edges[:-1] + edges[1:]) / 2
    return np.array(
        [seen[bins == b].mean() if (bins == b).any() else midpoints[b] for b in range(N_BINS)]
    )


def _log(probability: float) -> float:
    return float(np.log(max(float(probability), 1e-300)))


def _hour_buckets(market: IntraHourMarket, first_hour: int, last_hour: int) -> list[int]:
    return [hour_bucket(market.hour_start_utc(h)) for h in range(first_hour, last_hour)]


def _soft_counts(
    model: DeviationModel, x: NDArray[np.float64], states: NDArray[np.float64], buckets: list[int]
) -> NDArray[np.float64]:
    counts = np.zeros((N_BUCKETS, GRID_POINTS, N_BINS))
    for h in range(x.shape[0]):
        for k in range(x.shape[1]):
            if not np.isfinite(x[h, k]):
                continue
            i, w = model.grid_weights(float(states[h, k]))
            b = _bin_of(float(x[h, k]))
            counts[buckets[h], i, b] += w
            counts[buckets[h], i + 1, b] += 1 - w
    return counts


def _shrunk(counts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Each bucket toward the pooled chain, the pooled chain toward the marginal."""
    marginal = counts.sum(axis=(0, 1)) + MARGINAL_PRIOR  # no bin is impossible
    marginal = marginal / marginal.sum()
    pooled = counts.sum(axis=0)
    pooled = (pooled + POOLED_PRIOR * marginal) / (pooled.sum(axis=1, keepdims=True) + POOLED_PRIOR)
    rows = counts.sum(axis=2, keepdims=True)
    return np.asarray((counts + BUCKET_PRIOR * pooled[None]) / (rows + BUCKET_PRIOR))


SMOOTHINGS = (0.0, 0.5, 0.7, 0.8, 0.9, 0.95)
TRANSFORMS: tuple[Transform, ...] = ("asinh", "identity")


def select_deviation_model(
    market: IntraHourMarket, first_hour: int, last_hour: int
) -> tuple[DeviationModel, dict[tuple[float, Transform], float]]:
    """The model chosen on the training hours alone: each (λ, transform) is fitted on their
    first two thirds and scored by `horizon_log_likelihood` on the last third; the best is
    refitted on all of them. Returns it and every candidate's score."""
    split = first_hour + 2 * (last_hour - first_hour) // 3
    scores = {
        (smoothing, transform): fit_deviation_model(
            market, first_hour, split, smoothing, transform
        ).horizon_log_likelihood(market, split, last_hour)
        for smoothing in SMOOTHINGS
        for transform in TRANSFORMS
    }
    smoothing, transform = max(scores, key=lambda key: scores[key])
    chosen = fit_deviation_model(market, first_hour, last_hour, smoothing, transform)
    return chosen, scores
