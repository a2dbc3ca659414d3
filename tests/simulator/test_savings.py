"""`rtp-battery savings`: the report's bills, its bound, its months — on files the test writes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from controller.cli import main
from controller.core.battery import PAPER_BATTERY
from controller.core.home import HomeRule
from controller.core.home_energy import HomeEnergy, format_home_csv
from controller.core.prices import HourlyPriceSeries, format_price_csv
from controller.core.timestamps import format_iso_utc
from controller.errors import HomeEnergyCoverageError
from simulator.evaluation.savings import PERFECT, HomePolicy, load_home_policy, savings_report
from simulator.world.household import (
    DEFAULT_HOUSEHOLD,
    SOLAR_HOUSEHOLD,
    HouseholdSpec,
    synthesize_household,
)
from tests.conftest import random_series
from tests.intra_hour_market import spiky_market

MODELS = Path(__file__).resolve().parents[2] / "models"
APRIL_30_UTC = 1_714_453_200  # 2024-04-30T05:00:00Z: Chicago midnight, a month boundary ahead


def _home(
    prices: HourlyPriceSeries, interval_s: int = 3600, spec: HouseholdSpec = DEFAULT_HOUSEHOLD
) -> HomeEnergy:
    return synthesize_household(prices.start_utc, prices.end_utc, spec, 1, interval_s)


@pytest.mark.parametrize(
    ("export", "solar", "grid_charging"),
    [
        ("full", False, True),
        ("none", False, True),
        ("solar_only", True, True),  # PV exports, the battery does not
        ("full", True, False),  # the battery charges from surplus PV only
    ],
)
def test_report_bills_months_and_bound(export: str, solar: bool, grid_charging: bool) -> None:
    if solar:
        pytest.importorskip("pvlib")
    prices = random_series(24 * 9, seed=2, start_utc=APRIL_30_UTC)
    home = _home(prices, spec=SOLAR_HOUSEHOLD if solar else DEFAULT_HOUSEHOLD)
    assert home.has_pv == solar
    rule = HomeRule(export, grid_charging)  # type: ignore[arg-type]
    report = savings_report(prices, prices, home, rule, PAPER_BATTERY, progress=False)
    assert [p.name for p in report.policies] == [PERFECT, "day-ahead planner"]
    assert report.months == ["2024-04", "2024-05"]
    # the bill without a battery is the meter at each hour's price (PV exported: the net)
    net = home.net_kwh(prices.hour_start_utc(1), len(prices) - 1, 3600)
    assert report.bill_without_usd == pytest.approx(
        float(net @ prices.prices_cents_per_kwh[1:]) / 100
    )
    perfect, planner = report.policies
    assert perfect.pct_of_perfect == pytest.approx(100.0)
    assert 0 < planner.savings_usd <= perfect.savings_usd + 1e-9
    for policy in report.policies:
        assert sum(m.savings_usd for m in policy.months) == pytest.approx(policy.savings_usd)
        for month, without in zip(policy.months, report.bill_without_by_month_usd, strict=True):
            assert month.bill_without_usd - month.bill_with_usd == pytest.approx(month.savings_usd)
            assert month.bill_without_usd == pytest.approx(without)


def test_no_export_saves_at_most_the_bill() -> None:
    """Without export, at prices ≥ 0, the battery can only displace the home's own supply
    charge (at negative prices charging itself earns, so there the bill may go below 0)."""
    raw = random_series(24 * 6, seed=8)
    prices = HourlyPriceSeries(raw.start_utc, np.abs(raw.prices_cents_per_kwh))
    report = savings_report(
        prices, prices, _home(prices), HomeRule("none"), PAPER_BATTERY, progress=False
    )
    full = savings_report(
        prices, prices, _home(prices), HomeRule("full"), PAPER_BATTERY, progress=False
    )
    assert report.policies[0].savings_usd <= report.bill_without_usd
    assert full.policies[0].savings_usd > report.policies[0].savings_usd


def test_five_minute_prints_add_nowcast_mpc() -> None:
    market = spiky_market(hours=96)
    home = synthesize_household(
        market.start_utc, market.hour_start_utc(96), DEFAULT_HOUSEHOLD, 0, 300
    )
    report = savings_report(
        market, market.day_ahead, home, HomeRule("none"), PAPER_BATTERY, progress=False
    )
    assert [p.name for p in report.policies] == [PERFECT, "day-ahead planner", "nowcast_mpc"]
    assert report.cadence == "5min"
    best = report.policies[0].savings_usd
    assert all(p.savings_usd <= best + 1e-9 for p in report.policies)


def _bundled(name: str) -> HomePolicy:
    """A bundled home policy as `savings --bundle models/NAME` loads it."""
    return load_home_policy(MODELS / name, name)[0]


def test_hourly_prices_as_prints_are_each_hours_mean() -> None:
    from controller.core.intra_hour import IntraHourMarket

    prices = random_series(72, seed=5)
    market = IntraHourMarket.from_hourly(prices, prices)
    np.testing.assert_array_equal(market.billed_cents_per_kwh, prices.prices_cents_per_kwh)
    assert np.ptp(market.prints_cents_per_kwh, axis=1).max() == 0.0  # twelve equal prints
    np.testing.assert_array_equal(market.prints_cents_per_kwh[:, 0], market.billed_cents_per_kwh)


def test_the_hourly_home_bundle_decides_hourly_prices() -> None:
    raw = random_series(24 * 8, seed=4)
    prices = HourlyPriceSeries(raw.start_utc, np.abs(raw.prices_cents_per_kwh))
    load = _home(prices)
    bundle = _bundled("da-home")
    report = savings_report(
        prices, prices, load, HomeRule("none"), PAPER_BATTERY, progress=False, policy=bundle
    )
    assert [p.name for p in report.policies] == [PERFECT, "day-ahead planner", "da-home"]
    assert report.start_utc == format_iso_utc(prices.start_utc + 48 * 3600)  # the rows' history
    perfect, planner, trained = (p.savings_usd for p in report.policies)
    assert 0 < trained <= perfect + 1e-9 and 0 < planner <= perfect + 1e-9
    with pytest.raises(ValueError, match="models/da5-home with 5-minute prints"):
        savings_report(
            prices, prices, load, HomeRule("none"), PAPER_BATTERY, policy=_bundled("da5-home")
        )
    with pytest.raises(ValueError, match="give --day-ahead"):
        savings_report(prices, None, load, HomeRule("none"), PAPER_BATTERY, policy=bundle)


def test_load_that_misses_the_prices_is_refused() -> None:
    prices = random_series(48, seed=1)
    elsewhere = synthesize_household(
        prices.end_utc, prices.end_utc + 86_400, DEFAULT_HOUSEHOLD, 0, 3600
    )
    with pytest.raises(HomeEnergyCoverageError, match="covers none"):
        savings_report(prices, None, elsewhere, HomeRule(), PAPER_BATTERY, progress=False)


def test_cli_writes_table_json_and_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prices = random_series(24 * 9, seed=2, start_utc=APRIL_30_UTC)
    (tmp_path / "prices.csv").write_text(format_price_csv(prices), encoding="utf-8")
    (tmp_path / "load.csv").write_text(format_home_csv(_home(prices, 1800)), encoding="utf-8")
    out = tmp_path / "out"
    code = main(
        [
            "savings",
            "--prices",
            str(tmp_path / "prices.csv"),
            "--day-ahead",
            "same",
            "--load",
            str(tmp_path / "load.csv"),
            "--export",
            "none",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    printed = capsys.readouterr().out
    assert code == 0
    assert "2024-05" in printed and "day-ahead planner" in printed
    data = json.loads((out / "savings.json").read_text(encoding="utf-8"))
    assert data["rule"] == {"export": "none", "grid_charging": True}
    assert (out / "savings.png").stat().st_size > 10_000
    assert "| total |" in (out / "savings.md").read_text(encoding="utf-8")


def test_cli_refuses_pv_twice(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prices = random_series(48, seed=2)
    home = HomeEnergy(prices.start_utc, 3600, np.ones(48), np.full(48, 0.5))
    (tmp_path / "prices.csv").write_text(format_price_csv(prices), encoding="utf-8")
    (tmp_path / "load.csv").write_text(format_home_csv(home), encoding="utf-8")
    code = main(
        [
            "savings",
            "--prices",
            str(tmp_path / "prices.csv"),
            "--load",
            str(tmp_path / "load.csv"),
            "--pv",
            str(tmp_path / "load.csv"),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert code == 2
    assert "has a pv_kwh column already" in capsys.readouterr().err


def test_cli_refuses_a_pv_file_with_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    prices = random_series(48, seed=2)
    home = HomeEnergy(prices.start_utc, 3600, np.ones(48), np.zeros(48))
    (tmp_path / "prices.csv").write_text(format_price_csv(prices), encoding="utf-8")
    (tmp_path / "load.csv").write_text(format_home_csv(home), encoding="utf-8")
    args = [
        "savings",
        "--prices",
        str(tmp_path / "prices.csv"),
        "--load",
        str(tmp_path / "load.csv"),
    ]
    assert main([*args, "--pv", str(tmp_path / "load.csv"), "--out", str(tmp_path / "o")]) == 2
    assert "--pv takes a PV-only file" in capsys.readouterr().err


def test_five_minute_prints_decide_from_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--start is the first decided day: the 48 hours before it are the views' history."""
    from controller.core.print_series import PrintSeries
    from controller.price_files import save_price_file, save_print_file

    market = spiky_market(hours=120)
    save_print_file(
        tmp_path / "prints.csv",
        PrintSeries(market.start_utc + 300, market.prints_cents_per_kwh.ravel()),
    )
    assert market.day_ahead is not None
    save_price_file(tmp_path / "da.csv", market.day_ahead)
    load = synthesize_household(
        market.start_utc, market.hour_start_utc(120), DEFAULT_HOUSEHOLD, 0, 300
    )
    (tmp_path / "load.csv").write_text(format_home_csv(load), encoding="utf-8")
    code = main(
        [
            "savings",
            "--prices",
            str(tmp_path / "prints.csv"),
            "--day-ahead",
            str(tmp_path / "da.csv"),
            "--load",
            str(tmp_path / "load.csv"),
            "--start",
            "2024-06-03",
            "--out",
            str(tmp_path / "o"),
            "--no-progress",
        ]
    )
    assert code == 0
    data = json.loads((tmp_path / "o" / "savings.json").read_text(encoding="utf-8"))
    assert data["start_utc"] == "2024-06-03T05:00:00Z"  # Chicago midnight of --start
