"""Gymnasium environment: the paper's MDP as a thin shell over `controller.core`.

### Action space — `Discrete(3)`
| value | action    | effect on charge w (kWh)        |
|-------|-----------|---------------------------------|
| 0     | idle      | w                               |
| 1     | charge    | w + min(P, W - w)               |
| 2     | discharge | w - min(P, w)                   |

### Observation space — `Box(49,)`, float32
The 48 most recent known hourly prices (¢/kWh, raw, oldest first; hours h-48 … h-1), then w.

### Reward
Change of asset value in cents: `w_h (p_h - p_{h-1})` (paper profile; see accounting.py).

### Episode
Starts at the first hour with 48 prior prices, charge = the spec's initial charge (0); one step
per hour; terminates when the series runs out. No truncation, no randomness: `reset(seed=…)`
is accepted for API compatibility and the rollout is identical for every seed.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from controller.core import battery
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.observation import build_observation
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import PROFILES, Profile


class BatteryEnv(gym.Env[NDArray[np.float32], np.int64]):
    """One episode = one pass over a gap-free hourly price series."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium declares it so)

    def __init__(self, series: HourlyPriceSeries, profile: Profile = PROFILES["paper"]) -> None:
        series.require_no_gaps()
        if len(series) <= profile.observation.n_prices + 1:
            raise ValueError(
                f"series has {len(series)} hours; need more than {profile.observation.n_prices + 1}"
            )
        self.series = series
        self.profile = profile
        self._prices = series.prices_cents_per_kwh
        low, high = profile.observation.bounds(profile.battery)
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)
        self.action_space = gym.spaces.Discrete(len(Action))
        self._hour = profile.observation.n_prices
        self._charge_kwh = profile.battery.initial_charge_kwh

    def _observation(self) -> NDArray[np.float32]:
        return build_observation(
            self.profile.observation,
            self._prices[: self._hour],
            self._charge_kwh,
            self.series.hour_start_utc(self._hour),
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start of the episode: hour 48, charge = the spec's initial charge."""
        super().reset(seed=seed)
        self._hour = self.profile.observation.n_prices
        self._charge_kwh = self.profile.battery.initial_charge_kwh
        return self._observation(), {"hour_index": self._hour}

    def step(
        self, action: int | np.int64
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        """One hour: move energy, pay the price change on the held charge, advance."""
        spec = self.profile.battery
        hour = self._hour
        result = battery.step(spec, self._charge_kwh, Action(int(action)))
        reward = step_reward_cents(
            spec, self._charge_kwh, result, float(self._prices[hour]), float(self._prices[hour - 1])
        )
        self._charge_kwh = result.charge_kwh
        self._hour += 1
        terminated = self._hour >= len(self._prices)
        info = {"hour_index": hour, "charge_kwh": self._charge_kwh}
        observation = self._observation()  # after the last hour: the final window
        return observation, float(reward), terminated, False, info
