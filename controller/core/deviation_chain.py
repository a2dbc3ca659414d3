"""The deviation chain: how ComEd's 5-minute prints wander around the day-ahead price, as
plain arrays with the probabilities, likelihoods and sampler a planner and a learner need.

Why its own module: core/deviation_model.py fits and chooses it on training days; this is the
fitted object itself, which the bundle stores (controller/model/deviation.py), the stochastic
DP plans on (core/sdp.py) and the trainer samples from.

The chain (its fit in core/deviation_model.py):
- the deviation of a print is x = print − the day-ahead price of its billing hour (¢/kWh);
- the state after a print is e = λ·e_prev + (1 − λ)·f(x), f = asinh (or the identity), on a
  16-point grid;
- the next print falls in one of 19 fixed deviation bins (`BIN_EDGES_CENTS`), each valued at
  its training mean, with P(bin | e) per bucket of the print's billing hour (one of two
  schemes, core/deviation_buckets.py).

Everything is plain arrays (`as_arrays` / `from_arrays`), so a bundle can carry it without
pickle. `sample_prints` draws 5-minute prints for given day-ahead prices.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from controller.core.deviation_buckets import (
    N_BUCKETS,
    BucketScheme,
    hour_bucket,
    tercile_bucket,
)
from controller.core.intra_hour import IntraHourMarket
from controller.core.prices import HourlyPriceSeries
from controller.core.prints import PRINTS_PER_HOUR
from controller.core.timestamps import HOUR_S

__all__ = [
    "BIN_EDGES_CENTS",
    "GRID_POINTS",
    "N_BINS",
    "DeviationModel",
    "Transform",
    "bin_of",
    "day_ahead_of_hours",
    "deviations",
    "log_probability",
]

BIN_EDGES_CENTS = np.array(
    [-10, -5, -3, -2, -1.25, -0.75, -0.4, -0.15, 0.15, 0.4, 0.75, 1.25, 2, 3, 5, 10, 20, 50],
    dtype=np.float64,
)
"""The 18 edges of the 19 deviation bins (¢/kWh): fine near 0, wide in the spike tail."""
N_BINS = BIN_EDGES_CENTS.size + 1
GRID_POINTS = 16
Transform = Literal["asinh", "identity"]


def deviations(market: IntraHourMarket) -> NDArray[np.float64]:
    """Each print minus its billing hour's day-ahead price, shape (hours, 12); NaN where the
    print or the day-ahead price is missing."""
    if market.day_ahead is None:
        raise ValueError("a deviation model needs the day-ahead prices of the market's hours")
    day_ahead = day_ahead_of_hours(market.day_ahead, market.start_utc, market.hours)
    return np.asarray(market.prints_cents_per_kwh - day_ahead[:, None])


def day_ahead_of_hours(
    series: HourlyPriceSeries, start_utc: int, hours: int
) -> NDArray[np.float64]:
    """The day-ahead prices of `hours` hours from `start_utc` (NaN outside the series)."""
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
    scheme: BucketScheme = "hour_of_day"
    """Which bucket a billing hour's prints are drawn from (core/deviation_buckets.py)."""
    tercile_edges_cents: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    """The day-ahead tercile edges of the training hours (the `day_ahead_tercile` scheme)."""

    def bucket(self, hour_start_utc: int, day_ahead_cents: float) -> int:
        """The bucket of a billing hour, from its start and its day-ahead price (the
        `hour_of_day` scheme ignores the price)."""
        if self.scheme == "hour_of_day":
            return hour_bucket(hour_start_utc)
        return tercile_bucket(self.tercile_edges_cents, day_ahead_cents)

    def hour_buckets(self, market: IntraHourMarket, first_hour: int, last_hour: int) -> list[int]:
        """The bucket of each of the market's hours [first_hour, last_hour)."""
        day_ahead = np.full(last_hour - first_hour, np.nan)
        if market.day_ahead is not None:
            start_utc = market.hour_start_utc(first_hour)
            day_ahead = day_ahead_of_hours(market.day_ahead, start_utc, last_hour - first_hour)
        return [
            self.bucket(market.hour_start_utc(h), float(day_ahead[h - first_hour]))
            for h in range(first_hour, last_hour)
        ]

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
            bucket = self.bucket(start_utc + h * HOUR_S, float(day_ahead_cents_per_kwh[h]))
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
        states, buckets = self.states_before(x), self.hour_buckets(market, 0, last_hour)
        logs = [
            log_probability(
                self.next_bin_probs(float(states[h, k]), buckets[h])[bin_of(float(x[h, k]))]
            )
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
        buckets = np.repeat(self.hour_buckets(market, 0, last_hour), PRINTS_PER_HOUR)
        moves, logs = self.grid_transitions(), []
        for t in range(first_hour * PRINTS_PER_HOUR, x.size - horizon):
            i, w = self.grid_weights(float(states[t]))
            belief = np.zeros(GRID_POINTS)
            belief[i], belief[i + 1] = w, 1 - w
            for k in range(t, t + horizon):
                if np.isfinite(x[k]):
                    column = self.transitions[buckets[k], :, bin_of(float(x[k]))]
                    logs.append(log_probability(float(belief @ column)))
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
            "buckets_day_ahead_tercile": np.array([1.0 if self.tercile else 0.0]),
            "tercile_edges_cents": self.tercile_edges_cents,
        }

    @property
    def tercile(self) -> bool:
        """Whether the buckets are the day-ahead price's terciles."""
        return self.scheme == "day_ahead_tercile"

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
        scheme, edges = _scheme_from_arrays(arrays)
        transform: Transform = "asinh" if asinh else "identity"
        return cls(smoothing, transform, grid, values, transitions, scheme, edges)


def _scheme_from_arrays(
    arrays: dict[str, NDArray[np.float64]],
) -> tuple[BucketScheme, NDArray[np.float64]]:
    """The bucket scheme and its edges; arrays saved before the scheme was recorded are
    `hour_of_day` models."""
    flag = arrays.get("buckets_day_ahead_tercile")
    if flag is None or float(np.asarray(flag).ravel()[0]) == 0.0:
        return "hour_of_day", np.empty(0)
    edges = np.asarray(arrays.get("tercile_edges_cents", np.empty(0)), dtype=np.float64)
    if edges.shape != (N_BUCKETS - 1,) or not np.isfinite(edges).all() or edges[1] < edges[0]:
        raise ValueError(f"deviation model tercile edges {edges} are not two increasing prices")
    return "day_ahead_tercile", edges


def bin_of(deviation_cents: float) -> int:
    """The deviation bin a deviation falls in (0 … 18)."""
    return int(np.searchsorted(BIN_EDGES_CENTS, deviation_cents, side="right"))


def log_probability(probability: float) -> float:
    """log p, floored so that an impossible bin costs a large finite penalty, not −inf."""
    return float(np.log(max(float(probability), 1e-300)))
