"""`sdp_mpc` (core/sdp.py): with no deviation to fear it is the day-ahead slot plan, it solves
once per day-ahead run, and it decides only on what the timing model has published."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY
from controller.core.deviation_model import BIN_EDGES_CENTS, DeviationModel, fit_deviation_model
from controller.core.intra_hour import IntraHourMarket, SlotView, slot_rollout
from controller.core.nowcast import nowcast_mpc
from controller.core.prices import HourlyPriceSeries
from controller.core.sdp import SdpPlanner, sdp_mpc
from tests.intra_hour_market import START_UTC, spiky_market

N_BINS = BIN_EDGES_CENTS.size + 1
ZERO_BIN = int(np.searchsorted(BIN_EDGES_CENTS, 0.0, side="right"))


def _calm_model() -> DeviationModel:
    """A chain that always draws the bin valued 0: prints are the day-ahead prices."""
    values = np.linspace(-20, 60, N_BINS)
    values[ZERO_BIN] = 0.0
    transitions = np.zeros((3, 16, N_BINS))
    transitions[:, :, ZERO_BIN] = 1.0
    return DeviationModel(0.5, "asinh", np.linspace(-1, 1, 16), values, transitions)


def _day_ahead_market(hours: int = 120) -> IntraHourMarket:
    day_ahead = 3 + 2 * np.sin(np.arange(hours + 48) * 2 * np.pi / 24) + (np.arange(hours + 48) % 7)
    prints = np.repeat(day_ahead[:hours, None], 12, axis=1)
    series = HourlyPriceSeries(START_UTC, day_ahead)
    return IntraHourMarket(START_UTC, prints, day_ahead[:hours].copy(), series)


def test_without_deviations_it_earns_what_the_day_ahead_slot_plan_earns() -> None:
    market = _day_ahead_market()
    sdp = slot_rollout(market, PAPER_BATTERY, sdp_mpc(PAPER_BATTERY, _calm_model()), 48, 96)
    plan = slot_rollout(market, PAPER_BATTERY, nowcast_mpc(PAPER_BATTERY, 0.0), 48, 96)
    assert sdp.profit_usd == pytest.approx(plan.profit_usd, abs=1e-9)
    assert sdp.profit_usd > 0


def test_one_solve_serves_every_slot_of_a_day_ahead_run() -> None:
    market = spiky_market()
    planner = SdpPlanner(PAPER_BATTERY, fit_deviation_model(market, 0, 48), 1)
    for slot in range(24):  # two hours of slots: the published run does not change
        view = (
            SlotView(market, 60, slot % 12, 1) if slot < 12 else SlotView(market, 61, slot - 12, 1)
        )
        planner.q_values(view, 5.0)
    assert planner.solves <= 2  # at most once more, where tomorrow's prices get published


def test_a_print_not_yet_published_does_not_move_the_decision() -> None:
    market = spiky_market()
    model = fit_deviation_model(market, 0, 48)
    view = SlotView(market, 70, 5, 1)  # prints of positions 0..3 of hour 70 are published
    unpublished = market.prints_cents_per_kwh.copy()
    unpublished[70, 4:] += 50.0  # a spike the decision cannot know of yet
    other = SlotView(replace(market, prints_cents_per_kwh=unpublished), 70, 5, 1)
    a = SdpPlanner(PAPER_BATTERY, model, 1).q_values(view, 5.0)
    b = SdpPlanner(PAPER_BATTERY, model, 1).q_values(other, 5.0)
    assert np.array_equal(a, b)
    published = market.prints_cents_per_kwh.copy()
    published[70, 3] += 50.0  # the newest published print spikes: the values move
    moved = SlotView(replace(market, prints_cents_per_kwh=published), 70, 5, 1)
    assert not np.array_equal(a, SdpPlanner(PAPER_BATTERY, model, 1).q_values(moved, 5.0))


def test_ties_go_to_idle() -> None:
    market = _day_ahead_market()
    flat = replace(
        market,
        prints_cents_per_kwh=np.full_like(market.prints_cents_per_kwh, 3.0),
        day_ahead=HourlyPriceSeries(START_UTC, np.full(168, 3.0)),
    )
    decide = sdp_mpc(PAPER_BATTERY, _calm_model())
    assert decide(SlotView(flat, 60, 3, 1), 5.0) is Action.IDLE


def test_the_q_table_is_every_level_s_q_values() -> None:
    """The `da5-sdp` plan hint reads the table; the decision reads one row: the same numbers."""
    market = spiky_market()
    planner = SdpPlanner(PAPER_BATTERY, fit_deviation_model(market, 0, 48), 1)
    view = SlotView(market, 60, 5, 1)
    table = planner.q_table(view)
    levels = planner.planner.levels_kwh
    assert table.shape == (len(levels), 3)
    for s in (0, 7, len(levels) // 2, len(levels) - 1):
        np.testing.assert_array_equal(table[s], planner.q_values(view, float(levels[s])))
    some = np.array([3, 40])
    np.testing.assert_array_equal(planner.q_table(view, some), table[some])
    assert len({tuple(row) for row in np.round(table, 6)}) > 1  # the levels differ


def test_a_view_with_another_latency_is_refused() -> None:
    planner = SdpPlanner(PAPER_BATTERY, fit_deviation_model(spiky_market(), 0, 48), 1)
    with pytest.raises(ValueError, match="latency"):
        planner.q_table(SlotView(spiky_market(), 60, 5, 2))


def test_it_plans_on_the_model_s_bucket_of_each_hour() -> None:
    """A tercile model is the hour-of-day model with the same chains when each hour's
    day-ahead tercile is its hour-of-day group — and differs when the prices say otherwise."""
    from controller.core.deviation_model import hour_bucket

    market = spiky_market(hours=120)
    clock = fit_deviation_model(market, 0, 96, smoothing=0.5)
    terciles = replace(clock, scheme="day_ahead_tercile", tercile_edges_cents=np.array([1.5, 2.5]))
    as_clock = np.array([1.0 + hour_bucket(START_UTC + h * 3600) for h in range(168)])
    same = replace(market, day_ahead=HourlyPriceSeries(START_UTC, as_clock))
    views = [SlotView(same, 100, 0, 1), SlotView(same, 100, 1, 1), SlotView(same, 105, 7, 1)]
    for view in views:
        np.testing.assert_array_equal(
            SdpPlanner(PAPER_BATTERY, terciles, 1).q_table(view),
            SdpPlanner(PAPER_BATTERY, clock, 1).q_table(view),
        )
    shifted = replace(market, day_ahead=HourlyPriceSeries(START_UTC, np.roll(as_clock, 6)))
    view = SlotView(shifted, 100, 4, 1)
    assert not np.array_equal(
        SdpPlanner(PAPER_BATTERY, terciles, 1).q_table(view),
        SdpPlanner(PAPER_BATTERY, clock, 1).q_table(view),
    )


def _expected_by_bins(
    planner: SdpPlanner, values: np.ndarray, bucket: int, into: bool
) -> np.ndarray:
    """E[V'] the slow way: bin by bin, interpolating e' and σ' on their grids."""
    from controller.core.sdp import SIGMA_GRID_CENTS

    model = planner.model
    expected = np.zeros_like(values)
    for g, point in enumerate(model.state_grid):
        for b, x in enumerate(model.bin_values_cents):
            i, w = model.grid_weights(
                float(model.smoothing * point + (1 - model.smoothing) * model.f(x))
            )
            along_e = w * values[:, i, :] + (1 - w) * values[:, i + 1, :]  # (levels, σ)
            for s, sigma in enumerate(SIGMA_GRID_CENTS):
                target = sigma + x if into else 0.0
                clipped = min(max(target, SIGMA_GRID_CENTS[0]), SIGMA_GRID_CENTS[-1])
                j = min(int(np.searchsorted(SIGMA_GRID_CENTS, clipped, side="right")) - 1, 15)
                v = (SIGMA_GRID_CENTS[j + 1] - clipped) / (
                    SIGMA_GRID_CENTS[j + 1] - SIGMA_GRID_CENTS[j]
                )
                moved = v * along_e[:, j] + (1 - v) * along_e[:, j + 1]
                expected[:, g, s] += model.transitions[bucket, g, b] * moved
    return expected


def test_the_expectation_over_the_next_print_is_the_exact_interpolated_sum() -> None:
    """The solve's matrix products (one per slot, for every level at once) are the DP's
    expectation bin by bin, to rounding."""
    planner = SdpPlanner(PAPER_BATTERY, fit_deviation_model(spiky_market(), 0, 96), 1)
    values = np.random.default_rng(0).normal(0, 50, (5, 16, 17))
    buckets = (0, 1, 2)
    for position, into in ((4, True), (11, False)):  # σ grows inside the hour, restarts after
        assert planner._published_next(buckets, 1, position)[1] is into
        fast = planner._expected_next(values, buckets, 1, position)
        bucket = planner._published_next(buckets, 1, position)[0]
        np.testing.assert_allclose(
            fast, _expected_by_bins(planner, values, bucket, into), rtol=1e-12, atol=1e-10
        )
