"""Gymnasium environment: the paper's MDP as a thin shell over `controller.core`.

### Action space — `Discrete(3)`
| value | action    | effect on charge w (kWh)        |
|-------|-----------|---------------------------------|
| 0     | idle      | w                               |
| 1     | charge    | w + min(P, W - w)               |
| 2     | discharge | w - min(P, w)                   |

### Observation space — `Box(49,)`, float32 (paper profile)
The 48 most recent known hourly prices (¢/kWh, raw, oldest first; hours h-48 … h-1), then w.
Other profiles use the observation specs in `controller/core/observation.py` (day-ahead
profiles need the market's day-ahead prices).

### Reward
Change of asset value in cents: `w_h (p_h - p_{h-1})` (paper profile; see accounting.py).

### Episode
Starts at the first hour with 48 prior prices (or the period's first hour), charge = the
spec's initial charge (0); one step per hour; terminates when the period runs out. No
truncation, no randomness: `reset(seed=…)` is accepted for API compatibility and the rollout is
identical for every seed.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from controller.core import battery
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.market import Market, Period
from controller.core.observation import ObservationBuilder
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import PROFILES, Profile
from controller.errors import PriceSeriesTooShortError

__all__ = ["BatteryEnv"]

MIN_EPISODE_HOURS = 2
"""Steps an episode needs (as before): a one-hour episode ends on its first step."""


class BatteryEnv(gym.Env[NDArray[np.float32], np.int64]):
    """One episode = one pass over a gap-free hourly price series (or a period of a market)."""

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium declares it so)

    def __init__(
        self,
        series: HourlyPriceSeries | Period,
        profile: Profile = PROFILES["paper"],
    ) -> None:
        history_hours = profile.observation.n_prices
        if isinstance(series, HourlyPriceSeries):
            series.require_hours(  # before Period, whose "bad period" would not name the file
                history_hours + MIN_EPISODE_HOURS,
                f"an episode of profile {profile.name!r} ({history_hours} hours of observation "
                f"history, then at least {MIN_EPISODE_HOURS} hours)",
            )
            series = Period(Market(series, name=series.name), history_hours, len(series))
        series.market.prices.require_no_gaps()
        if profile.observation.needs_day_ahead and series.market.day_ahead is None:
            raise ValueError(
                f"profile {profile.name!r} observes day-ahead prices: pass a Period of a Market "
                "with day-ahead prices (simulator.evaluation.markets)"
            )
        if series.first_index < history_hours or series.hours < MIN_EPISODE_HOURS:
            prices = series.market.prices
            raise PriceSeriesTooShortError(
                prices.source or "<prices>",
                series.hours,
                MIN_EPISODE_HOURS,
                f"period {series.label or '?'} [{series.first_index}, {series.last_index}) of "
                f"{len(prices)} hours: an episode of profile {profile.name!r} starts after at "
                f"least {history_hours} hours of history and has at least {MIN_EPISODE_HOURS} "
                "hours",
            )
        self.period = series
        self.series = series.market.prices
        self.profile = profile
        self.builder = ObservationBuilder(profile.observation, profile.battery)
        self._prices = self.series.prices_cents_per_kwh
        low, high = profile.observation.bounds(profile.battery)
        self.observation_space = gym.spaces.Box(low=low, high=high, dtype=np.float32)
        self.action_space = gym.spaces.Discrete(len(Action))
        self._hour = series.first_index
        self._charge_kwh = profile.battery.initial_charge_kwh

    def _observation(self) -> NDArray[np.float32]:
        hour = self._hour  # after the last hour: the final window (never used for learning)
        day_ahead = (
            self.period.market.day_ahead_at(min(hour, self.period.last_index - 1), WINDOW_HOURS)
            if self.profile.observation.needs_day_ahead
            else None
        )
        return self.builder.build(
            self._prices[:hour], self._charge_kwh, self.series.hour_start_utc(hour), day_ahead
        )

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start of the episode: the period's first hour, charge = the spec's initial charge."""
        super().reset(seed=seed)
        self._hour = self.period.first_index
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
        terminated = self._hour >= self.period.last_index
        info = {"hour_index": hour, "charge_kwh": self._charge_kwh}
        observation = self._observation()
        return observation, float(reward), terminated, False, info
