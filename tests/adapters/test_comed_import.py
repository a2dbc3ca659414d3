"""`rtp-battery prices import --comed-raw`: a saved raw export → 5-minute and hourly CSVs."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.adapters.comed.archive import import_raw_export
from controller.core.errors import PriceFileError
from controller.price_files import load_price_file, load_print_file

HOUR_MS = 1_717_218_000_000  # 2024-06-01T05:00:00Z = Chicago midnight


def _export(prices: dict[int, float]) -> str:
    """Text-format items newest first, like the API."""
    return ",".join(f"{HOUR_MS + 300_000 * k}:{p}" for k, p in sorted(prices.items(), reverse=True))


def test_exports_joined_by_double_commas_are_merged_with_gaps_explicit(tmp_path: Path) -> None:
    first = {k: 1.0 + k for k in range(0, 14)}  # k=0 is the previous hour's last print
    second = {k: 1.0 + k for k in range(13, 25) if k != 20}  # overlap at 13, one missing
    raw = tmp_path / "raw.txt"
    raw.write_text(_export(second) + ",," + _export(first))
    result = import_raw_export(raw, tmp_path / "out")
    prints = load_print_file(result.five_minute_path)
    assert prints.first_end_utc == HOUR_MS // 1000 + 300  # the cut-off hour before is dropped
    assert len(prints) == 24 and prints.missing == 1
    hourly = load_price_file(result.hourly_path)
    assert list(hourly.n_intervals if hourly.n_intervals is not None else []) == [12, 11]
    assert hourly.prices_cents_per_kwh[0] == pytest.approx(np.mean(np.arange(2, 14)))
    assert result.hours_below_rule == 0
    assert result.five_minute_path.name == "comed_5min_20240601_20240601.csv"


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        (_export({1: 1.0, 2: 2.0}) + ",," + _export({2: 3.0, 3: 1.0}), "two prices"),
        ("<html>maintenance</html>", "not a ComEd raw export"),
        (None, "cannot be read"),
    ],
)
def test_a_bad_export_is_refused_naming_the_file(
    tmp_path: Path, text: str | None, problem: str
) -> None:
    raw = tmp_path / "raw.txt"
    if text is not None:
        raw.write_text(text)
    with pytest.raises(PriceFileError, match=problem) as error:
        import_raw_export(raw, tmp_path / "out")
    assert str(raw) in str(error.value)
    assert not (tmp_path / "out").exists()


def test_the_shared_export_gives_the_shared_hourly_file(
    comed_raw_2024: Path, comed_rt_2024_csv: Path, tmp_path: Path
) -> None:
    completed = subprocess.run(
        [
            *(sys.executable, "-m", "controller.cli", "prices", "import"),
            *("--comed-raw", str(comed_raw_2024), "--out", str(tmp_path)),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "hours have fewer than 10 prints" in completed.stdout
    imported = load_price_file(tmp_path / "comed_hourly_20240501_20240731.csv")
    shared = load_price_file(comed_rt_2024_csv)
    assert imported.start_utc == shared.start_utc and len(imported) == len(shared)
    # the shared file is rounded to 4 decimals
    np.testing.assert_allclose(
        imported.prices_cents_per_kwh, shared.prices_cents_per_kwh, atol=5e-5
    )
    np.testing.assert_array_equal(imported.n_intervals, shared.n_intervals)
    prints = load_print_file(tmp_path / "comed_5min_20240501_20240731.csv")
    assert len(prints) == 12 * len(shared)
