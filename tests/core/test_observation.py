import math

import numpy as np
import pytest

from controller.core.battery import PAPER_BATTERY
from controller.core.observation import (
    PAPER_OBSERVATION,
    TOD_OBSERVATION,
    ObservationError,
    build_observation,
    time_features,
)

PRICES = np.arange(60, dtype=float) / 10


def test_paper_observation_is_48_raw_prices_then_charge() -> None:
    obs = build_observation(PAPER_OBSERVATION, PRICES, 8.5)
    assert obs.dtype == np.float32 and obs.shape == (49,)
    assert np.array_equal(obs[:48], PRICES[-48:].astype(np.float32)) and obs[48] == 8.5
    low, high = PAPER_OBSERVATION.bounds(PAPER_BATTERY)
    assert (low[48], high[48]) == (0.0, 13.5) and len(PAPER_OBSERVATION.features()) == 49


def test_incomplete_windows_are_refused() -> None:
    with pytest.raises(ObservationError, match="need 48"):
        build_observation(PAPER_OBSERVATION, PRICES[:47], 0.0)
    holed = PRICES.copy()
    holed[-3] = np.nan
    with pytest.raises(ObservationError, match="missing"):
        build_observation(PAPER_OBSERVATION, holed, 0.0)


def test_time_features_follow_chicago_local_time_across_dst() -> None:
    # 2025-03-09: 01:00 CST is 07:00Z; the next UTC hour is 03:00 CDT (02:00 does not exist)
    assert time_features(1_741_503_600)[:2] == pytest.approx(
        (math.sin(2 * math.pi / 24), math.cos(2 * math.pi / 24))
    )
    assert time_features(1_741_503_600 + 3600)[:2] == pytest.approx(
        (math.sin(2 * math.pi * 3 / 24), math.cos(2 * math.pi * 3 / 24))
    )
    assert time_features(1_741_503_600)[2] == 1.0  # a Sunday


def test_tod_observation_appends_time_features_and_needs_the_hour() -> None:
    obs = build_observation(TOD_OBSERVATION, PRICES, 5.0, 1_741_503_600)
    assert obs.shape == (52,) and obs[48] == 5.0 and obs[51] == 1.0
    low, high = TOD_OBSERVATION.bounds(PAPER_BATTERY)
    assert np.all(low[49:] == -1) and np.all(high[49:] == 1)
    with pytest.raises(ObservationError, match="needs the decided hour"):
        build_observation(TOD_OBSERVATION, PRICES, 5.0)
