"""Roll a trained policy over a series through the same core the daemon uses.

This is the per-step path: one observation built by `ObservationBuilder.build` and one forward
pass per hour, exactly as the daemon decides. The batched path (`observation_table` +
`fast_dqn.greedy_actions`) must give the same actions; a test checks it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.core.accounting import DecideFn, RolloutResult, rollout
from controller.core.actions import Action
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.market import Market, Period
from controller.core.observation import ObservationBuilder
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import Profile
from controller.model.loader import Sb3DqnPolicy

__all__ = ["evaluate_policy", "policy_decide_fn"]


def policy_decide_fn(
    policy: Sb3DqnPolicy, profile: Profile, market: Market | HourlyPriceSeries
) -> DecideFn:
    """Wrap a policy as a causal `decide(known_prices, charge)` for `accounting.rollout`.

    The decided hour is the one after the known prices: `len(known)` in the market's series.
    """
    if isinstance(market, HourlyPriceSeries):
        market = Market(market)
    builder = ObservationBuilder(profile.observation, profile.battery)
    needs_day_ahead = profile.observation.needs_day_ahead

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        hour = len(known)
        day_ahead = market.day_ahead_at(hour, WINDOW_HOURS) if needs_day_ahead else None
        observation = builder.build(
            known, charge_kwh, market.prices.hour_start_utc(hour), day_ahead
        )
        return policy.decide(observation).action

    return decide


def evaluate_policy(
    policy: Sb3DqnPolicy, series: HourlyPriceSeries | Period, profile: Profile
) -> RolloutResult:
    """Greedy rollout over a whole series (the paper's evaluation) or over a period."""
    if isinstance(series, HourlyPriceSeries):
        series = Period(Market(series), profile.observation.n_prices, len(series))
    return rollout(
        series.market.prices,
        profile.battery,
        policy_decide_fn(policy, profile, series.market),
        first_index=series.first_index,
        last_index=series.last_index,
    )
