"""A fitted model of ComEd's real-time deviation from the day-ahead price, print by print: how
the chain (core/deviation_chain.py) is fitted and chosen on training days.

Why: a planner that knows only the expected price never holds charge back for a spike that
*may* come; a model of how prints wander around the day-ahead price lets a stochastic DP value
that option, and lets a learner practise on simulated years instead of twenty real days.

The fit (by counting, on training days only):
- the state grid is 16 quantiles of the training states, counted softly (linear weights on the
  two nearest grid points); each of the 19 bins is valued at its training mean;
- P(bin | e) is counted per *bucket* of the next print's billing hour, by one of two schemes
  (core/deviation_buckets.py): three Chicago hour-of-day groups (22–7, 7–12 with 20–22, 12–20),
  or the tercile of the hour's day-ahead price (edges from the training hours); each bucket is
  shrunk toward the pooled chain (Dirichlet weight `BUCKET_PRIOR`), the pooled chain toward the
  marginal (`POOLED_PRIOR`), and the marginal carries `MARGINAL_PRIOR` of every bin;
- the choice (`choose_deviation_model`), on the last third of the training days: λ and the
  transform by the likelihood of the next 24 prints, within each bucket scheme; the scheme by
  the one-step likelihood of its best (λ, transform).

This module also re-exports the chain's public names, so `deviation_model` stays the one
import for the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from controller.core.deviation_buckets import (
    BUCKET_SCHEMES,
    N_BUCKETS,
    BucketScheme,
    hour_bucket,
    tercile_edges,
)
from controller.core.deviation_chain import (
    BIN_EDGES_CENTS,
    GRID_POINTS,
    N_BINS,
    DeviationModel,
    Transform,
    bin_of,
    day_ahead_of_hours,
    deviations,
)
from controller.core.intra_hour import IntraHourMarket

__all__ = [
    "BIN_EDGES_CENTS",
    "BUCKET_PRIOR",
    "BUCKET_SCHEMES",
    "GRID_POINTS",
    "MARGINAL_PRIOR",
    "POOLED_PRIOR",
    "SMOOTHINGS",
    "TRANSFORMS",
    "BucketScheme",
    "DeviationModel",
    "DeviationSelection",
    "Transform",
    "choose_deviation_model",
    "deviations",
    "fit_deviation_model",
    "hour_bucket",
    "select_deviation_model",
]

BUCKET_PRIOR = 10.0
POOLED_PRIOR = 2.0
MARGINAL_PRIOR = 0.5
"""Pseudo-count of every bin in the marginal (a bin the training days never saw is rare, not
impossible: a test day's first 50 ¢ spike must not have probability 0)."""


def fit_deviation_model(
    market: IntraHourMarket,
    first_hour: int,
    last_hour: int,
    smoothing: float = 0.8,
    transform: Transform = "asinh",
    scheme: BucketScheme = "hour_of_day",
) -> DeviationModel:
    """Count the chain on hours [first_hour, last_hour) of `market` — the training days only:
    nothing after `last_hour` is read (the tercile edges are those hours' day-ahead prices)."""
    if not 0.0 <= smoothing < 1.0:
        raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
    x = deviations(market)[first_hour:last_hour]
    seen = x[np.isfinite(x)]
    if seen.size < 10 * N_BINS:
        raise ValueError(f"{seen.size} prints are too few to fit a deviation model")
    edges = np.empty(0)
    if scheme == "day_ahead_tercile":
        assert market.day_ahead is not None  # deviations() needs it
        start_utc = market.hour_start_utc(first_hour)
        edges = tercile_edges(day_ahead_of_hours(market.day_ahead, start_utc, len(x)))
    bins = np.searchsorted(BIN_EDGES_CENTS, seen, side="right")
    values = _bin_values(seen, bins)
    probe = DeviationModel(
        smoothing, transform, np.zeros(GRID_POINTS), values, _uniform(), scheme, edges
    )
    states = probe.states_before(x)
    buckets = probe.hour_buckets(market, first_hour, last_hour)
    grid = np.quantile(states[np.isfinite(states)], np.linspace(0, 1, GRID_POINTS))
    grid = np.maximum.accumulate(grid + np.arange(GRID_POINTS) * 1e-9)  # strictly increasing
    counted = DeviationModel(smoothing, transform, grid, values, _uniform(), scheme, edges)
    counts = _soft_counts(counted, x, states, buckets)
    return DeviationModel(smoothing, transform, grid, values, _shrunk(counts), scheme, edges)


def _uniform() -> NDArray[np.float64]:
    return np.full((N_BUCKETS, GRID_POINTS, N_BINS), 1.0 / N_BINS)


def _bin_values(seen: NDArray[np.float64], bins: NDArray[np.int64]) -> NDArray[np.float64]:
    edges = np.concatenate([[BIN_EDGES_CENTS[0] - 5], BIN_EDGES_CENTS, [BIN_EDGES_CENTS[-1] + 50]])
    midpoints = (edges[:-1] + edges[1:]) / 2
    return np.array(
        [seen[bins == b].mean() if (bins == b).any() else midpoints[b] for b in range(N_BINS)]
    )


def _soft_counts(
    model: DeviationModel, x: NDArray[np.float64], states: NDArray[np.float64], buckets: list[int]
) -> NDArray[np.float64]:
    counts = np.zeros((N_BUCKETS, GRID_POINTS, N_BINS))
    for h in range(x.shape[0]):
        for k in range(x.shape[1]):
            if not np.isfinite(x[h, k]):
                continue
            i, w = model.grid_weights(float(states[h, k]))
            b = bin_of(float(x[h, k]))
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


@dataclass(frozen=True)
class DeviationSelection:
    """What `choose_deviation_model` chose, with every score it chose by (each a mean
    log-probability per print on the last third of the training hours)."""

    model: DeviationModel
    """The chosen scheme's model, refitted on all the training hours."""
    per_scheme: dict[BucketScheme, DeviationModel]
    """Each scheme's best (λ, transform), refitted on all the training hours."""
    horizon_scores: dict[tuple[BucketScheme, float, Transform], float]
    """The next-24-prints likelihood of every (scheme, λ, transform) fitted on the first two
    thirds: what λ and the transform are chosen by, within a scheme."""
    one_step_scores: dict[BucketScheme, float]
    """The one-step likelihood of each scheme's best (λ, transform): what the scheme is chosen
    by."""


def choose_deviation_model(
    market: IntraHourMarket,
    first_hour: int,
    last_hour: int,
    schemes: tuple[BucketScheme, ...] = BUCKET_SCHEMES,
) -> DeviationSelection:
    """The model chosen on the training hours alone. Every (scheme, λ, transform) is fitted on
    their first two thirds; within a scheme, λ and the transform with the best
    `horizon_log_likelihood` on the last third win (the one-step likelihood alone prefers a
    chain with no memory); among the schemes, the best `log_likelihood` (one step: which
    bucket explains the next print better). Ties go to the earlier candidate."""
    split = first_hour + 2 * (last_hour - first_hour) // 3
    horizon: dict[tuple[BucketScheme, float, Transform], float] = {}
    one_step: dict[BucketScheme, float] = {}
    per_scheme: dict[BucketScheme, DeviationModel] = {}
    for scheme in schemes:
        fits = {
            (smoothing, transform): fit_deviation_model(
                market, first_hour, split, smoothing, transform, scheme
            )
            for smoothing in SMOOTHINGS
            for transform in TRANSFORMS
        }
        scores = {
            key: fit.horizon_log_likelihood(market, split, last_hour) for key, fit in fits.items()
        }
        smoothing, transform = max(scores, key=lambda key: scores[key])
        horizon |= {(scheme, *key): score for key, score in scores.items()}
        one_step[scheme] = fits[smoothing, transform].log_likelihood(market, split, last_hour)
        per_scheme[scheme] = fit_deviation_model(
            market, first_hour, last_hour, smoothing, transform, scheme
        )
    chosen = max(one_step, key=lambda scheme: one_step[scheme])
    return DeviationSelection(per_scheme[chosen], per_scheme, horizon, one_step)


def select_deviation_model(
    market: IntraHourMarket, first_hour: int, last_hour: int
) -> tuple[DeviationModel, dict[tuple[float, Transform], float]]:
    """The model `choose_deviation_model` chooses, and the horizon score of every (λ,
    transform) of its bucket scheme."""
    selection = choose_deviation_model(market, first_hour, last_hour)
    scheme = selection.model.scheme
    scores = {
        (smoothing, transform): score
        for (of, smoothing, transform), score in selection.horizon_scores.items()
        if of == scheme
    }
    return selection.model, scores
