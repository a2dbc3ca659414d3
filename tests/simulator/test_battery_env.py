import numpy as np
import pytest

from controller.core.accounting import rollout
from controller.core.market import Market, Period
from controller.core.profiles import PROFILES
from simulator.training.battery_env import BatteryEnv
from tests.conftest import random_series


@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_env_passes_gymnasium_and_sb3_checks(profile: str) -> None:
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    series = random_series(200, 0)
    period = Period(Market(series, series), 48, len(series))  # a day-ahead-priced market
    gym_check(BatteryEnv(period, PROFILES[profile]), skip_render_check=True)
    sb3_check(BatteryEnv(period, PROFILES[profile]), warn=True)


def test_day_ahead_profile_without_day_ahead_prices_is_refused() -> None:
    with pytest.raises(ValueError, match="observes day-ahead prices"):
        BatteryEnv(random_series(200, 0), PROFILES["da"])


def _run(env: BatteryEnv, actions: np.ndarray, seed: int) -> tuple[list[np.ndarray], list[float]]:
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, terminated, _, _ = env.step(int(action))
        observations.append(obs)
        rewards.append(reward)
        if terminated:
            break
    return observations, rewards


def test_same_seed_same_rollout_and_episode_is_the_papers() -> None:
    series = random_series(150, 4)
    actions = np.random.default_rng(0).integers(0, 3, 500)
    env = BatteryEnv(series)
    first = _run(env, actions, seed=1)
    second = _run(env, actions, seed=1)
    other_seed = _run(BatteryEnv(series), actions, seed=99)
    for a, b in ((first, second), (first, other_seed)):
        assert all(np.array_equal(x, y) for x, y in zip(a[0], b[0], strict=True))
        assert a[1] == b[1]
    assert len(first[1]) == 150 - 48  # one step per hour from the first with 48 prior prices
    obs0 = first[0][0]
    assert obs0.dtype == np.float32 and obs0.shape == (49,)
    assert np.array_equal(obs0[:48], series.prices_cents_per_kwh[:48].astype(np.float32))
    assert obs0[48] == 0.0


def test_env_rewards_equal_core_rollout() -> None:
    series = random_series(120, 5)
    actions = np.random.default_rng(5).integers(0, 3, 120 - 48)
    _, rewards = _run(BatteryEnv(series), actions, seed=0)
    core = rollout(series, PROFILES["paper"].battery, lambda k, c: actions[len(k) - 48])
    assert np.array_equal(np.array(rewards), core.reward_cents)
