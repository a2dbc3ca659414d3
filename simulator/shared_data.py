"""Where the shared real price series live (never copied into the repo).

`RTP_BATTERY_DATA_DIR` overrides; otherwise `../shared/data` beside the checkout.
"""

from __future__ import annotations

import os
from pathlib import Path

from controller.price_files import load_price_file

__all__ = ["REPO_ROOT", "full_year_series_paths", "shared_data_dir"]

REPO_ROOT = Path(__file__).resolve().parent.parent
FULL_YEAR_HOURS = 8760


def shared_data_dir() -> Path:
    """Directory holding `comed/*.csv` (may not exist; callers say so)."""
    override = os.environ.get("RTP_BATTERY_DATA_DIR")
    return Path(override) if override else REPO_ROOT.parent / "shared" / "data"


def comed_series_paths() -> list[Path]:
    """All hourly price CSVs in the shared data, sorted by name."""
    return sorted((shared_data_dir() / "comed").glob("*.csv"))


def full_year_series_paths() -> list[Path]:
    """The series with at least a full year of hours (the paper protocol's inputs)."""
    return [p for p in comed_series_paths() if len(load_price_file(p)) >= FULL_YEAR_HOURS]
