"""End-to-end proof that live == offline.

30 days of real ComEd prices replayed through the real controller process (clock = "mqtt")
and the real replay process, over a real mosquitto and real HTTP, with the bundled SB3 model,
make exactly the hour-by-hour actions and the profit (to the cent) of `rtp-battery evaluate`
on the same hours. The bundled model observes day-ahead prices, so the replay also serves
ComEd's day-ahead feed (published 16:30 the day before) and the controller fetches, stores and
masks it live; the offline side builds the same observations from the CSV. A paper-profile
bundle (history only) is replayed too, so both observation paths are proven.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from controller.core.profiles import get_profile
from controller.model.bundle import read_manifest
from controller.price_files import load_price_file, save_price_file
from simulator.evaluation import evaluate as ev
from simulator.shared_data import REPO_ROOT
from tests.conftest import Broker, wait_until
from tests.replay_run import replay_through_controller

DEFAULT_MODEL = REPO_ROOT / "models" / "da-hourly"
DAYS = 30
HISTORY_HOURS = 48


def _assert_live_equals_offline(
    summary: dict, model: Path, prices: Path, day_ahead: Path | None, hours: int
) -> None:
    assert (summary["hours"], summary["missed_hours"]) == (hours, 0)
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    assert {row["reason"] for row in ledger} == {"policy"}
    profile = get_profile(read_manifest(model).profile)
    report = ev.evaluate(
        [prices], ev.load_models([model], profile), profile, [day_ahead] if day_ahead else None
    )
    offline = report.rollouts[(report.series[0].name, read_manifest(model).name)]
    assert [row["action"] for row in ledger] == [
        ("idle", "charge", "discharge")[a] for a in offline.actions
    ]
    assert len(set(offline.actions.tolist())) == 3  # the month exercises every action
    assert [float(row["charge_before_kwh"]) for row in ledger] == list(offline.charge_before_kwh)
    assert round(summary["profit_usd"], 2) == round(offline.profit_usd, 2)
    assert summary["optimum_usd"] == pytest.approx(report.series[0].optimum_usd, abs=1e-9)


def test_bundled_day_ahead_model_live_matches_offline_hour_by_hour(
    tmp_path: Path, mosquitto: Broker, comed_rt_2024_csv: Path, comed_da_2024_csv: Path
) -> None:
    if not (DEFAULT_MODEL / "manifest.json").is_file():
        pytest.fail(f"the bundled model {DEFAULT_MODEL} is missing")
    profile = get_profile(read_manifest(DEFAULT_MODEL).profile)
    assert profile.observation.needs_day_ahead, "the bundled model is the day-ahead agent"
    series = load_price_file(comed_rt_2024_csv)
    day_ahead = load_price_file(comed_da_2024_csv)
    start = day_ahead.start_utc - HISTORY_HOURS * 3600  # the first decision has day-ahead prices
    month = series.slice_utc(start, start + (HISTORY_HOURS + DAYS * 24) * 3600)
    prices = tmp_path / "month.csv"
    save_price_file(prices, month)
    summary = replay_through_controller(
        tmp_path, mosquitto, DEFAULT_MODEL, prices, comed_da_2024_csv
    )
    _assert_live_equals_offline(summary, DEFAULT_MODEL, prices, comed_da_2024_csv, DAYS * 24)
    stored = (tmp_path / "controller" / "day_ahead.sqlite3").is_file()
    assert stored, "the controller keeps the day-ahead prices it fetched in SQLite"


PAPER_MODEL = (
    REPO_ROOT / "benchmarks" / "results" / "paper_protocol_models" / "pjm_rto_rt_hourly_2016"
)


def test_history_only_model_live_matches_offline_hour_by_hour(
    tmp_path: Path, mosquitto: Broker, comed_rt_2024_csv: Path
) -> None:
    series = load_price_file(comed_rt_2024_csv)
    week = series.slice_utc(series.start_utc, series.hour_start_utc(HISTORY_HOURS + 7 * 24))
    prices = tmp_path / "week.csv"
    save_price_file(prices, week)
    summary = replay_through_controller(tmp_path, mosquitto, PAPER_MODEL, prices, None)
    _assert_live_equals_offline(summary, PAPER_MODEL, prices, None, 7 * 24)
    # the replay cleared its retained clock: the next `clock = "mqtt"` controller is not
    # driven to a time nobody replays (it was left on the broker before)
    assert _retained_before(
        mosquitto, "rtp-battery/e2e/sim/clock", "rtp-battery/e2e/battery/availability"
    ) == {"rtp-battery/e2e/battery/availability": b"offline"}


def _retained_before(broker: Broker, topic: str, sentinel: str) -> dict[str, bytes]:
    """The retained messages of `topic` and then of `sentinel` (which must hold one): the
    broker sends a subscription's retained messages in order, so once the sentinel's is in,
    `topic`'s would have come first."""
    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion

    seen: dict[str, bytes] = {}
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="retained-check")
    client.on_message = lambda c, u, m: seen.__setitem__(m.topic, bytes(m.payload))
    client.connect(broker.host, broker.port)
    client.loop_start()
    client.subscribe(topic, qos=1)
    client.subscribe(sentinel, qos=1)
    wait_until(lambda: sentinel in seen, 10, f"the retained {sentinel}")
    client.disconnect()
    client.loop_stop()
    return seen


def test_real_5_minute_prints_live_match_offline_hour_by_hour(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    """The replay serves ComEd's real prints (not twelve copies of each hourly mean); the
    controller averages what it polled, and `evaluate` reads the same 5-minute file."""
    from controller.adapters.comed.archive import import_raw_export
    from controller.price_files import load_print_file, save_print_file

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    day_ahead = load_price_file(comed_da_2024_csv)
    start = day_ahead.start_utc - HISTORY_HOURS * 3600
    days = 5
    prints = load_print_file(imported.five_minute_path).hours_between(
        start, start + (HISTORY_HOURS + days * 24) * 3600
    )
    hourly = prints.hourly()
    counts = hourly.n_intervals if hourly.n_intervals is not None else []
    assert min(counts) >= 10  # every hour passes the live ≥ 10-of-12 rule
    assert len(set(prints.prices_cents_per_kwh[:24].tolist())) > 2  # real, varying prints
    path = tmp_path / "prints.csv"
    save_print_file(path, prints)
    summary = replay_through_controller(tmp_path, mosquitto, DEFAULT_MODEL, path, comed_da_2024_csv)
    _assert_live_equals_offline(summary, DEFAULT_MODEL, path, comed_da_2024_csv, days * 24)
    from controller.stores.prices import PriceStore

    store = PriceStore(tmp_path / "controller" / "prices.sqlite3")
    first_day = start + HISTORY_HOURS * 3600
    polled = store.prints_between(first_day, first_day + 24 * 3600)
    expected = [p for p in prints.points() if first_day < p.epoch_s <= first_day + 24 * 3600]
    assert polled == expected  # the controller stored ComEd's real prints, print by print


def test_an_owners_reserve_holds_live_and_offline_alike(
    tmp_path: Path, mosquitto: Broker, comed_rt_2024_csv: Path, comed_da_2024_csv: Path
) -> None:
    """`battery.reserve_percent = 30` on the real daemon and replay, and `evaluate` with the
    same reserve: the same hour-by-hour actions and profit; the battery never goes below the
    reserve once above it; and the optimum pays for the reserve."""
    from controller.core.profiles import with_reserve

    days = 4
    series = load_price_file(comed_rt_2024_csv)
    start = load_price_file(comed_da_2024_csv).start_utc - HISTORY_HOURS * 3600
    prices = tmp_path / "prices.csv"
    save_price_file(prices, series.slice_utc(start, start + (HISTORY_HOURS + days * 24) * 3600))
    summary = replay_through_controller(
        tmp_path,
        mosquitto,
        DEFAULT_MODEL,
        prices,
        comed_da_2024_csv,
        extra_config="[battery]\nreserve_percent = 30\n",
    )
    trained = get_profile(read_manifest(DEFAULT_MODEL).profile)
    profile = with_reserve(trained, 30)
    reserve = profile.battery.reserve_kwh
    assert reserve == pytest.approx(49 / 12)  # 30 % of 13.5 kWh, up to the 1/12 kWh grid
    models = ev.load_models([DEFAULT_MODEL], trained)
    report = ev.evaluate([prices], models, profile, [comed_da_2024_csv])
    (entry,) = report.series
    offline = report.rollouts[(entry.name, entry.entries[-1].name)]
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    assert [row["action"] for row in ledger] == [
        ("idle", "charge", "discharge")[a] for a in offline.actions
    ]
    assert round(summary["profit_usd"], 2) == round(offline.profit_usd, 2)
    after = [float(row["charge_after_kwh"]) for row in ledger]
    above = next(i for i, c in enumerate(after) if c >= reserve)
    assert min(after[above:]) >= reserve - 1e-9
    assert any(abs(c - reserve) < 1e-9 for c in after)  # it did discharge down to the reserve
    unreserved = ev.evaluate([prices], models, trained, [comed_da_2024_csv])
    assert summary["optimum_usd"] == pytest.approx(entry.optimum_usd, abs=1e-9)
    assert entry.optimum_usd < unreserved.series[0].optimum_usd  # the reserve's cost
