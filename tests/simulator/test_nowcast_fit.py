"""The bundled default's hint rule is what `nowcast_fit` finds on the train days."""

from pathlib import Path

import pytest

from controller.adapters.comed.feed import parse_raw_export
from controller.core.intra_hour import IntraHourMarket
from controller.core.print_series import PrintSeries
from controller.core.profiles import get_profile
from controller.core.timestamps import parse_iso_utc
from controller.price_files import load_price_file
from simulator.training.nowcast_fit import carry_slopes

JUN_1_UTC = parse_iso_utc("2024-06-01T05:00:00Z")  # Chicago midnight
TRAIN_HOURS = (48, 48 + 20 * 24)  # Jun 1–20, after 48 hours of history


def test_da5_fit_profile_holds_the_carry_fitted_on_the_train_days(
    comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    parsed = parse_raw_export(comed_raw_2024.read_text())
    prints = PrintSeries.from_points(parsed.points, name="comed_5min_2024")
    start = JUN_1_UTC - 48 * 3600
    market = IntraHourMarket.from_prints(
        prints.hours_between(start, JUN_1_UTC + 61 * 24 * 3600),
        load_price_file(comed_da_2024_csv),
        "comed_5min_2024",
    )
    spec = get_profile("da5-fit").slot_observation
    assert spec is not None
    slopes = carry_slopes(market, TRAIN_HOURS)
    # the grid's best carry scale was 1.0 (benchmarks/intra_hour.py): the profile's carry is
    # the slopes themselves, rounded to 3 decimals
    assert spec.hint_carry == tuple(round(s, 3) for s in slopes)
    assert spec.hint_carry == pytest.approx(slopes, abs=5e-4)
    # a spike's excess decays over the next hours: the carry is positive and mostly falling
    assert all(c > 0 for c in spec.hint_carry) and spec.hint_carry[0] > spec.hint_carry[-1]
