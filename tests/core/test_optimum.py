import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core import battery
from controller.core.accounting import rollout, step_reward_cents
from controller.core.baselines import all_baselines
from controller.core.battery import PAPER_BATTERY
from controller.core.forecasts import median7_forecast, persistence_forecast
from controller.core.optimum import Planner, StateSpaceTooLarge, perfect_foresight
from controller.core.profiles import PROFILES
from tests.conftest import random_series


def _brute_force(spec, previous: float, prices: np.ndarray) -> float:  # type: ignore[no-untyped-def]
    best = -np.inf
    for plan in itertools.product(range(3), repeat=len(prices)):
        charge, total, before = spec.initial_charge_kwh, 0.0, previous
        for action, price in zip(plan, prices, strict=True):
            result = battery.step(spec, charge, action)
            total += step_reward_cents(spec, charge, result, price, before)
            charge, before = result.charge_kwh, price
        best = max(best, total)
    return float(best)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(1, 7), profile=st.sampled_from(sorted(PROFILES)))
def test_dp_equals_brute_force(seed: int, n: int, profile: str) -> None:
    spec = PROFILES[profile].battery
    prices = np.random.default_rng(seed).normal(3, 2, n + 1)
    result = Planner(spec).solve(float(prices[0]), prices[1:])
    assert result.value_cents == pytest.approx(_brute_force(spec, prices[0], prices[1:]), abs=1e-9)


def test_paper_reachable_levels() -> None:
    assert list(Planner(PAPER_BATTERY).levels_kwh) == [0, 3.5, 5, 8.5, 10, 13.5]


def test_optimal_actions_achieve_the_optimum() -> None:
    series = random_series(400, 11)
    optimum = perfect_foresight(series, PAPER_BATTERY)
    replay = rollout(series, PAPER_BATTERY, lambda k, c: optimum.actions[len(k) - 48])
    assert replay.total_reward_cents == pytest.approx(optimum.value_cents, abs=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_optimum_beats_every_baseline_and_random_policy(seed: int) -> None:
    series = random_series(24 * 14, seed)
    optimum = perfect_foresight(series, PAPER_BATTERY).value_cents
    for name, decide in all_baselines(PAPER_BATTERY).items():
        assert rollout(series, PAPER_BATTERY, decide).total_reward_cents <= optimum + 1e-9, name
    rng = np.random.default_rng(seed)
    for _ in range(20):
        value = rollout(series, PAPER_BATTERY, lambda k, c: int(rng.integers(0, 3)))
        assert value.total_reward_cents <= optimum + 1e-9


def test_forecasts_use_only_the_past() -> None:
    known = np.arange(24 * 8, dtype=float)
    assert list(persistence_forecast(known, 24)) == list(known[-24:])
    median = median7_forecast(known, 24)
    assert median[0] == np.median([known[len(known) - 24 * d] for d in range(1, 8)])


def test_persistence_mpc_wins_on_a_perfectly_periodic_series() -> None:
    from controller.core.prices import HourlyPriceSeries

    day = 3 + 2 * np.sin(np.arange(24) / 24 * 2 * np.pi)
    series = HourlyPriceSeries(0, np.tile(day, 10))
    mpc = rollout(series, PAPER_BATTERY, all_baselines(PAPER_BATTERY)["persistence_mpc"])
    optimum = perfect_foresight(series, PAPER_BATTERY)
    assert mpc.total_reward_cents > 0.9 * optimum.value_cents


def test_state_space_limit_is_an_error_not_an_approximation() -> None:
    from controller.core.battery import BatterySpec

    with pytest.raises(StateSpaceTooLarge):
        Planner(BatterySpec(round_trip_efficiency=0.83), max_states=50)
