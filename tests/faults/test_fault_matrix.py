"""The fault matrix on the real stack (mosquitto, controller process, replay process).

Each row injects one fault into a 4-day replay of real ComEd prices (June 2024, with the
day-ahead prices the bundled model observes) and checks, from the
controller's SQLite ledger and the replay's ledger: exactly one applied decision per hour, no
hour decided twice, nothing applied twice or after its validity, nothing lost; price faults
give `idle`/`stale_prices` on exactly the faulted hours, are counted in the metrics, and the
controller recovers in the next hour; every policy decision used the true prices and charge;
and decisions on unaffected hours equal the fault-free replay.
"""

from __future__ import annotations

import shutil
from datetime import UTC, datetime
from pathlib import Path
from zoneinfo import ZoneInfo

import pytest

from controller.price_files import load_price_file, save_price_file
from simulator.faults.harness import ScenarioResult, run_scenario
from simulator.faults.scenarios import FAULT_HOUR, SCENARIOS, Scenario
from simulator.faults.schedule import FaultSchedule, FaultSpec
from simulator.shared_data import REPO_ROOT
from simulator.world.synthetic import synthetic_day_ahead, synthetic_series

pytestmark = [
    pytest.mark.faults,
    pytest.mark.skipif(
        shutil.which("mosquitto") is None,
        reason="mosquitto not installed: apt-get install mosquitto (.ci/run does)",
    ),
]
MODEL = REPO_ROOT / "models" / "da-hourly"
DAYS = 4


@pytest.fixture(scope="module")
def day_ahead(comed_dir: Path) -> Path:
    return comed_dir / "pjm_comed_dayahead_hourly_2024_jun_jul.csv"


@pytest.fixture(scope="module")
def prices(comed_dir: Path, day_ahead: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    series = load_price_file(comed_dir / "comed_rt_hourly_2024_may_jul.csv")
    start = load_price_file(day_ahead).start_utc - 48 * 3600  # day-ahead from the first decision
    path = tmp_path_factory.mktemp("faults") / "prices.csv"
    save_price_file(path, series.slice_utc(start, start + (48 + 24 * DAYS) * 3600))
    return path


@pytest.fixture(scope="module")
def baseline(
    prices: Path, day_ahead: Path, tmp_path_factory: pytest.TempPathFactory
) -> ScenarioResult:
    work = tmp_path_factory.mktemp("none")
    return run_scenario("none", prices, FaultSchedule([]), work, MODEL, day_ahead=day_ahead)


def _common_invariants(result: ScenarioResult) -> None:
    assert result.hours() == DAYS * 24
    assert result.missed() == 0, "an hour had no applied command"
    assert len(result.decisions) == DAYS * 24, "not exactly one decision per hour"
    assert result.duplicates() == 0
    assert result.lost() == 0
    assert result.applied_not_decided() == 0, "the battery applied something not decided"
    assert result.stale_as_fresh() == 0, "a policy decision used stale or wrong inputs"
    assert result.controller_exit == 0, "the controller did not stop cleanly"


def test_fault_free_replay_is_all_policy(baseline: ScenarioResult) -> None:
    _common_invariants(baseline)
    assert baseline.affected_offsets() == []


@pytest.mark.parametrize("scenario", SCENARIOS, ids=[s.name for s in SCENARIOS])
def test_fault_row(
    scenario: Scenario, prices: Path, day_ahead: Path, baseline: ScenarioResult, tmp_path: Path
) -> None:
    result = run_scenario(
        scenario.name, prices, scenario.schedule, tmp_path, MODEL, day_ahead=day_ahead
    )
    _common_invariants(result)
    affected = result.affected_offsets()
    assert affected == list(scenario.expected_affected)
    assert all(result.replay_rows[i].reason == "stale_prices" for i in affected)
    assert all(result.replay_rows[i].action == "idle" for i in affected)
    assert result.recovery_hours() == 0, "no policy decision right after the fault"
    stale = result.metric("rtp_battery_decisions_total", action="idle", reason="stale_prices")
    assert stale == len(affected)
    if scenario.fetch_failure_kind:
        assert result.metric(
            "rtp_battery_price_fetch_failures_total", kind=scenario.fetch_failure_kind
        ) >= len(affected)
    first_change = affected[0] if affected else len(baseline.actions())
    assert result.actions()[:first_change] == baseline.actions()[:first_change]
    if not affected:  # process faults change no input: the whole replay is identical
        assert result.actions() == baseline.actions()
        assert result.faults_done == [f"{scenario.name}@{FAULT_HOUR}"]


@pytest.mark.parametrize("local_day", ["2025-03-09", "2025-11-02"])
def test_outage_across_a_dst_change_backfills_and_recovers(local_day: str, tmp_path: Path) -> None:
    chicago = ZoneInfo("America/Chicago")
    day = datetime.fromisoformat(local_day).replace(tzinfo=chicago)
    start = int(day.astimezone(UTC).timestamp()) - 4 * 86_400
    series = synthetic_series(start, 48 + 24 * 7, seed=5)
    path = tmp_path / "dst.csv"
    save_price_file(path, series)
    day_ahead = tmp_path / "dst_day_ahead.csv"
    save_price_file(day_ahead, synthetic_day_ahead(start - 86_400, 48 + 24 * 9))
    fault_hour = (int(day.astimezone(UTC).timestamp()) - start) // 3600 - 48 - 6
    schedule = FaultSchedule([FaultSpec("http_500", fault_hour, 26)])  # 26 h > the live 24 h
    result = run_scenario(
        f"dst-{local_day}", path, schedule, tmp_path / "run", MODEL, day_ahead=day_ahead
    )
    assert result.hours() == 24 * 7 and result.missed() == 0 and result.duplicates() == 0
    assert result.lost() == 0 and result.stale_as_fresh() == 0
    assert result.affected_offsets() == list(range(fault_hour, fault_hour + 26))
    assert result.recovery_hours() == 0, "the backfill across the DST change failed"
    assert len({d.hour_start_utc for d in result.decisions}) == 24 * 7


def test_day_ahead_outage_idles_only_while_today_is_unknown_and_recovers(
    prices: Path, day_ahead: Path, baseline: ScenarioResult, tmp_path: Path
) -> None:
    # 26 h from decided hour 10 (09:00 CDT on 2024-06-01): tomorrow's 17:00 fetch and the next
    # day's fetches fail, so from 00:00 on 2024-06-02 until the feed is back today is unknown
    schedule = FaultSchedule([FaultSpec("day_ahead_down", 10, 26)])
    result = run_scenario("day_ahead_down", prices, schedule, tmp_path, MODEL, day_ahead=day_ahead)
    _common_invariants(result)
    midnight = 25  # decided hour 25 is 00:00 CDT on 2024-06-02 (hour 0 is 23:00 on May 31)
    affected = result.affected_offsets()
    assert affected == list(range(midnight, 36))
    assert all(result.replay_rows[i].reason == "stale_day_ahead" for i in affected)
    assert all(result.replay_rows[i].action == "idle" for i in affected)
    assert result.recovery_hours() == 0
    idles = result.metric("rtp_battery_decisions_total", action="idle", reason="stale_day_ahead")
    assert idles == len(affected)
    assert result.metric("rtp_battery_price_fetch_failures_total", kind="unavailable") >= 11
    # before the outage nothing differs; tomorrow's prices missing at 17:00 change nothing yet
    assert result.actions()[:18] == baseline.actions()[:18]
