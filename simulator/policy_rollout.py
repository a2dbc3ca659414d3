"""Roll a trained policy over a series through the same core the daemon uses."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.adapters.sb3_policy import Sb3DqnPolicy
from controller.core.accounting import DecideFn, RolloutResult, rollout
from controller.core.actions import Action
from controller.core.observation import build_observation
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import Profile


def policy_decide_fn(policy: Sb3DqnPolicy, profile: Profile, series: HourlyPriceSeries) -> DecideFn:
    """Wrap a policy as a causal `decide(known_prices, charge)` for `accounting.rollout`.

    The decided hour is the one after the known prices: `len(known)` in `series`.
    """

    def decide(known: NDArray[np.float64], charge_kwh: float) -> Action:
        observation = build_observation(
            profile.observation, known, charge_kwh, series.hour_start_utc(len(known))
        )
        return policy.decide(observation).action

    return decide


def evaluate_policy(
    policy: Sb3DqnPolicy, series: HourlyPriceSeries, profile: Profile
) -> RolloutResult:
    """Greedy full-series rollout (the paper's evaluation)."""
    return rollout(
        series,
        profile.battery,
        policy_decide_fn(policy, profile, series),
        first_index=profile.observation.n_prices,
    )
