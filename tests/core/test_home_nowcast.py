"""The home nowcast's plan of the later hours: made from the run's anchor on the load metered
before it, so a planner started mid-day (a restarted daemon) plans what one that ran all day
plans, and a run published after the first step is planned when it arrives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.core.battery import PAPER_BATTERY
from controller.core.cadence import FIVE_MINUTES
from controller.core.home import HomeBattery, HomeRule
from controller.core.home_energy import HomeEnergy
from controller.core.home_nowcast import HomeNowcastPlanner, step_inputs
from controller.core.home_rollout import HomeMarket
from tests.intra_hour_market import START_UTC, spiky_market

BATTERY = HomeBattery(PAPER_BATTERY, HomeRule("none"), FIVE_MINUTES)


def _home(hours: int = 120) -> tuple[object, HomeMarket, np.ndarray]:
    market = spiky_market(hours=hours)
    rng = np.random.default_rng(5)
    n = hours * 12 + 7 * 288
    load = HomeEnergy(START_UTC - 7 * 86_400, 300, rng.gamma(2.0, 0.05, n), np.zeros(n))
    home = HomeMarket.over_hours(
        market.billed_cents_per_kwh, market.start_utc, load, FIVE_MINUTES, 48, hours
    )
    history = load.net_kwh(home.start_utc - 7 * 86_400, 7 * 288, 300)
    return market, home, history


def test_a_planner_started_mid_day_plans_what_one_that_ran_all_day_plans() -> None:
    market, home, history = _home()
    inputs = step_inputs(market, home, 48, history)  # type: ignore[arg-type]
    walked = HomeNowcastPlanner(BATTERY)
    tables = [walked.q_table(*inputs(step)) for step in range(len(home))]
    for step in (7, 150, 400, 700, 860):  # mornings, afternoons, after 17:00
        fresh = HomeNowcastPlanner(BATTERY).q_table(*inputs(step))
        assert fresh is not None and tables[step] is not None
        np.testing.assert_array_equal(fresh, tables[step])
    assert walked.solves <= 2 * (len(home) // 288 + 2)  # twice a day, not every step


def test_load_after_the_anchor_does_not_change_the_plan_and_load_before_it_does() -> None:
    market, home, history = _home()
    inputs = step_inputs(market, home, 48, history)  # type: ignore[arg-type]
    step = 500  # 17:40 Chicago: 8 steps after the 17:00 anchor
    view, known = inputs(step)
    since_anchor = 8
    after = known.copy()
    after[-since_anchor:] *= 3  # read after the anchor: the plan was made without them
    before = known.copy()
    before[-since_anchor - 300 :] *= 3  # the day before the anchor: the forecast's first lag
    plan = HomeNowcastPlanner(BATTERY).q_table(view, known)
    assert plan is not None
    np.testing.assert_array_equal(plan, HomeNowcastPlanner(BATTERY).q_table(view, after))
    other = HomeNowcastPlanner(BATTERY).q_table(view, before)
    assert other is not None and np.abs(other - plan).max() > 0.1


def test_a_run_published_after_the_first_step_is_planned_when_it_arrives() -> None:
    market, home, history = _home()
    inputs = step_inputs(market, home, 48, history)  # type: ignore[arg-type]
    planner = HomeNowcastPlanner(BATTERY)
    view, known = inputs(10)
    unpublished = replace(view, market=replace(view.market, day_ahead=None))
    assert planner.q_table(unpublished, known) is None  # nothing known: never guess
    later = planner.q_table(*inputs(11))
    assert later is not None
    np.testing.assert_array_equal(later, HomeNowcastPlanner(BATTERY).q_table(*inputs(11)))


def test_a_live_market_without_the_past_hours_day_ahead_plans_the_same() -> None:
    """The daemon's market holds the day-ahead prices from the hour before the decided one
    (app/slot_inputs.py), not back to the anchor: the plan must not need them."""
    market, home, history = _home()
    inputs = step_inputs(market, home, 48, history)  # type: ignore[arg-type]
    full = HomeNowcastPlanner(BATTERY)
    for step in (30, 200, 520):
        view, known = inputs(step)
        assert view.market.day_ahead is not None
        hour_utc = view.market.hour_start_utc(view.hour)
        cut = view.market.day_ahead.slice_utc(hour_utc - 3600, None)
        live = replace(view, market=replace(view.market, day_ahead=cut))
        got = HomeNowcastPlanner(BATTERY).q_table(live, known)
        want = full.q_table(view, known)
        assert got is not None and want is not None
        np.testing.assert_array_equal(got, want)
