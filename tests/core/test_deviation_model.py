"""The deviation model (core/deviation_model.py): fitted by counting on training hours only,
plain arrays in and out, a sampler whose prints look like what it was fitted on, and — on
ComEd's real prints — a one-step likelihood on unseen days better than the marginal's."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controller.core.deviation_model import (
    BIN_EDGES_CENTS,
    DeviationModel,
    deviations,
    fit_deviation_model,
    hour_bucket,
)
from controller.core.intra_hour import IntraHourMarket
from tests.intra_hour_market import START_UTC, spiky_market


def test_the_buckets_are_chicago_hours_of_day() -> None:
    midnight = START_UTC  # 2024-06-01T05:00Z = Chicago midnight (CDT)
    buckets = [hour_bucket(midnight + h * 3600) for h in range(24)]
    assert buckets == [0] * 7 + [1] * 5 + [2] * 8 + [1] * 2 + [0] * 2


def test_a_fit_is_a_chain_of_probabilities_on_an_increasing_grid() -> None:
    model = fit_deviation_model(spiky_market(), 48, 96)
    assert np.allclose(model.transitions.sum(axis=2), 1.0) and (model.transitions > 0).all()
    assert (np.diff(model.state_grid) > 0).all()
    edges = np.concatenate([[-np.inf], BIN_EDGES_CENTS, [np.inf]])
    for b, value in enumerate(model.bin_values_cents):
        assert edges[b] <= value <= edges[b + 1]  # each bin's mean lies in its bin


def test_only_the_training_hours_are_read() -> None:
    market = spiky_market()
    later = market.prints_cents_per_kwh.copy()
    later[80:] += 40.0  # a different future
    changed = replace(market, prints_cents_per_kwh=later)
    a, b = fit_deviation_model(market, 48, 80), fit_deviation_model(changed, 48, 80)
    assert np.array_equal(a.transitions, b.transitions)
    assert np.array_equal(a.state_grid, b.state_grid)


def test_the_arrays_round_trip_and_bad_ones_are_refused() -> None:
    model = fit_deviation_model(spiky_market(), 48, 96)
    again = DeviationModel.from_arrays(model.as_arrays())
    assert (again.smoothing, again.transform) == (model.smoothing, model.transform)
    for name, values in model.as_arrays().items():
        assert np.array_equal(again.as_arrays()[name], values), name
    broken = model.as_arrays() | {"transitions": model.transitions * 2}
    with pytest.raises(ValueError, match="not probabilities"):
        DeviationModel.from_arrays(broken)
    with pytest.raises(ValueError, match="smoothing"):
        DeviationModel.from_arrays(model.as_arrays() | {"smoothing": np.array([1.5])})


def test_sampled_prints_have_the_fitted_deviations() -> None:
    market = spiky_market(hours=240)
    model = fit_deviation_model(market, 0, 240)
    assert market.day_ahead is not None
    day_ahead = np.full(24 * 60, 3.0)
    prints = model.sample_prints(day_ahead, START_UTC, np.random.default_rng(0))
    assert prints.shape == (24 * 60, 12)
    drawn = np.searchsorted(BIN_EDGES_CENTS, (prints - 3.0).ravel(), side="right")
    seen = deviations(market)
    fitted = np.searchsorted(BIN_EDGES_CENTS, seen[np.isfinite(seen)], side="right")
    frequencies = [np.bincount(b, minlength=19) / b.size for b in (drawn, fitted)]
    assert np.abs(frequencies[0] - frequencies[1]).max() < 0.05


def test_on_real_prints_the_chain_forecasts_unseen_days_better_than_the_marginal(
    comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from simulator.evaluation.print_market import load_market, periods

    market: IntraHourMarket = load_market()
    split = periods(market)
    june = (split["train Jun 1–20"][0], split["validation Jun 21–30"][1])
    model = fit_deviation_model(market, *june, smoothing=0.5)
    marginal = replace(
        model,
        transitions=np.broadcast_to(model.transitions.mean(axis=(0, 1)), model.transitions.shape),
    )
    for period in ("test Jul 1–15", "test Jul 16–31"):
        chain = model.log_likelihood(market, *split[period])
        assert chain > marginal.log_likelihood(market, *split[period]) + 0.1, period


def test_the_grid_moves_are_probabilities() -> None:
    model = fit_deviation_model(spiky_market(), 48, 96)
    moves = model.grid_transitions()
    assert moves.shape == (3, 16, 16) and np.allclose(moves.sum(axis=2), 1.0)


def test_the_model_is_chosen_on_training_hours_by_its_forecast_of_the_next_two_hours() -> None:
    from controller.core.deviation_model import SMOOTHINGS, TRANSFORMS, select_deviation_model

    market = spiky_market(hours=144)
    chosen, scores = select_deviation_model(market, 48, 144)
    assert set(scores) == {(s, t) for s in SMOOTHINGS for t in TRANSFORMS}
    best = max(scores, key=lambda key: scores[key])
    assert (chosen.smoothing, chosen.transform) == best
    assert all(np.isfinite(v) for v in scores.values())


def _tercile_market(days: int = 6, seed: int = 0) -> IntraHourMarket:
    """Day-ahead prices cycling 1, 2, 3 ¢ hour by hour; prints calm around the cheap hours and
    wild around the dear ones — the day-ahead price, not the hour of day, says how wild."""
    from controller.core.prices import HourlyPriceSeries

    hours = 24 * days
    day_ahead = np.tile([1.0, 2.0, 3.0], (hours + 48) // 3 + 1)[: hours + 48]
    rng = np.random.default_rng(seed)
    noise = rng.normal(0, 1, (hours, 12)) * np.array([0.05, 0.5, 8.0])[np.arange(hours) % 3, None]
    prints = day_ahead[:hours, None] + noise
    series = HourlyPriceSeries(START_UTC, day_ahead)
    return IntraHourMarket(START_UTC, prints, prints.mean(axis=1), series)


def test_tercile_buckets_are_the_training_hours_day_ahead_terciles() -> None:
    market = _tercile_market()
    model = fit_deviation_model(market, 0, 72, scheme="day_ahead_tercile")
    assert model.scheme == "day_ahead_tercile"
    assert model.tercile_edges_cents.tolist() == pytest.approx([5 / 3, 7 / 3])
    assert model.hour_buckets(market, 0, 6) == [0, 1, 2, 0, 1, 2]
    assert model.bucket(START_UTC, float("nan")) == 1  # an unknown price: the middle
    assert model.bucket(START_UTC, 7 / 3) == 2  # an edge belongs to the bucket above
    assert hour_bucket(START_UTC) == 0 and model.bucket(START_UTC, 3.0) == 2  # not the clock
    calm, wild = model.transitions[0].mean(axis=0), model.transitions[2].mean(axis=0)
    middle = int(np.searchsorted(BIN_EDGES_CENTS, 0.0, side="right"))
    assert calm[middle] > 0.5 > wild[middle]  # each bucket counted its own hours


def test_the_scheme_with_the_higher_one_step_likelihood_is_chosen() -> None:
    from controller.core.deviation_model import choose_deviation_model, select_deviation_model

    by_price = choose_deviation_model(_tercile_market(), 0, 144)
    assert set(by_price.one_step_scores) == {"hour_of_day", "day_ahead_tercile"}
    assert by_price.one_step_scores["day_ahead_tercile"] > by_price.one_step_scores["hour_of_day"]
    assert by_price.model is by_price.per_scheme["day_ahead_tercile"]
    by_clock = choose_deviation_model(spiky_market(hours=144), 48, 144)  # the clock matters
    best = max(by_clock.one_step_scores, key=lambda s: by_clock.one_step_scores[s])
    assert by_clock.model.scheme == best
    for selection in (by_price, by_clock):  # each scheme's λ by its horizon score
        for scheme, model in selection.per_scheme.items():
            scores = {k[1:]: v for k, v in selection.horizon_scores.items() if k[0] == scheme}
            assert (model.smoothing, model.transform) == max(scores, key=lambda k: scores[k])
    chosen, scores = select_deviation_model(_tercile_market(), 0, 144)
    assert chosen.scheme == "day_ahead_tercile" and len(scores) == 12


def test_arrays_saved_before_the_scheme_load_as_hour_of_day_and_terciles_round_trip() -> None:
    model = fit_deviation_model(spiky_market(), 48, 96)
    old = {
        k: v
        for k, v in model.as_arrays().items()
        if k not in ("buckets_day_ahead_tercile", "tercile_edges_cents")
    }
    again = DeviationModel.from_arrays(old)
    assert again.scheme == "hour_of_day" and np.array_equal(again.transitions, model.transitions)
    tercile = fit_deviation_model(_tercile_market(), 0, 72, scheme="day_ahead_tercile")
    back = DeviationModel.from_arrays(tercile.as_arrays())
    assert back.scheme == "day_ahead_tercile"
    assert np.array_equal(back.tercile_edges_cents, tercile.tercile_edges_cents)
    with pytest.raises(ValueError, match="tercile edges"):
        DeviationModel.from_arrays(tercile.as_arrays() | {"tercile_edges_cents": np.array([3.0])})


def test_the_sampler_draws_each_hour_from_its_day_ahead_tercile() -> None:
    market = _tercile_market()
    model = fit_deviation_model(market, 0, 144, scheme="day_ahead_tercile")
    day_ahead = np.tile([1.0, 2.0, 3.0], 24 * 20)
    prints = model.sample_prints(day_ahead, START_UTC, np.random.default_rng(1))
    spread = [np.abs(prints[b::3] - day_ahead[b::3, None]).mean() for b in range(3)]
    assert spread[0] < spread[1] < spread[2]
