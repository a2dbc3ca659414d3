"""Shared fixtures: real price data (skipped with a message when ../shared is absent) and
small seeded synthetic series for fast property tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.core.prices import HourlyPriceSeries
from controller.shared_data import shared_data_dir

START_2024_UTC = 1_714_539_600  # 2024-05-01T05:00:00Z


def _require(path: Path) -> Path:
    if not path.exists():
        pytest.skip(
            f"shared data not found at {path}: put ../shared beside the checkout or set "
            "RTP_BATTERY_DATA_DIR"
        )
    return path


@pytest.fixture
def comed_dir() -> Path:
    """`../shared/data/comed` (skips the test when absent)."""
    return _require(shared_data_dir() / "comed")


@pytest.fixture
def comed_rt_2024_csv(comed_dir: Path) -> Path:
    """Real ComEd real-time hourly prices, May–Jul 2024."""
    return _require(comed_dir / "comed_rt_hourly_2024_may_jul.csv")


@pytest.fixture
def comed_raw_2024(comed_dir: Path) -> Path:
    """The raw 5-minute feed recording behind the 2024 hourly file."""
    return _require(comed_dir / "raw" / "comed_5minute_2024_may_jul.txt")


def random_series(n_hours: int, seed: int, start_utc: int = START_2024_UTC) -> HourlyPriceSeries:
    """A seeded, ComEd-like random walk with occasional negative prices (cents/kWh)."""
    rng = np.random.default_rng(seed)
    daily = 1.5 * np.sin(2 * np.pi * (np.arange(n_hours) % 24 - 8) / 24)
    prices = 2.5 + daily + np.cumsum(rng.normal(0, 0.3, n_hours)) + rng.normal(0, 0.8, n_hours)
    return HourlyPriceSeries(start_utc, np.round(prices, 4), name=f"random_{seed}")
