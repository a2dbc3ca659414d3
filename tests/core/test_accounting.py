import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.core.accounting import rollout
from controller.core.battery import PAPER_BATTERY, BatterySpec
from controller.core.profiles import PROFILES
from tests.conftest import random_series


def _random_policy(seed: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    return lambda known, charge: int(rng.integers(0, 3))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000), n=st.integers(50, 200), profile=st.sampled_from(sorted(PROFILES))
)
def test_sum_of_rewards_is_cash_pnl_plus_final_stored_value(
    seed: int, n: int, profile: str
) -> None:
    spec = PROFILES[profile].battery
    series = random_series(n, seed)
    result = rollout(series, spec, _random_policy(seed), first_index=48)
    rhs = result.cash_pnl_cents + result.final_stored_value_cents - result.initial_value_cents
    assert math.isclose(result.total_reward_cents, rhs, rel_tol=1e-9, abs_tol=1e-7)


def test_paper_reward_is_charge_times_price_change() -> None:
    series = random_series(80, 3)
    result = rollout(series, PAPER_BATTERY, _random_policy(3), first_index=48)
    p = series.prices_cents_per_kwh
    expected = result.charge_before_kwh * (p[48:] - p[47:-1])
    assert np.array_equal(result.reward_cents, expected)


def test_rollout_is_causal() -> None:
    series = random_series(60, 1)
    seen: list[int] = []

    def decide(known, charge):  # type: ignore[no-untyped-def]
        seen.append(len(known))
        return 0

    rollout(series, PAPER_BATTERY, decide, first_index=48)
    assert seen == list(range(48, 60))


def test_rollout_refuses_series_with_gaps() -> None:
    from controller.core.prices import HourlyPriceSeries
    from controller.errors import PriceGapError

    prices = random_series(60, 1).prices_cents_per_kwh.copy()
    prices[50] = np.nan
    with pytest.raises(PriceGapError, match="1 gap"):
        rollout(HourlyPriceSeries(0, prices), BatterySpec(), lambda k, c: 0)
