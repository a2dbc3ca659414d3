"""End-to-end proof that live == offline at the `5min` cadence.

Two days of ComEd's real 5-minute prints (with PJM's COMED-zone day-ahead prices) replayed in
5-minute lockstep through the real controller process (the bundle's `5min` cadence, clock =
"mqtt") and the real replay process, over a real mosquitto and real HTTP — the ComEd stand-in
revealing each print only a publication delay after its interval ends — with the bundled
default model (`models/default`, the 5-minute `da5-fit` agent) on two July days it never
trained or validated on. Slot by slot the battery applies exactly the actions
of the offline slot rollout (`rtp-battery evaluate`'s), the charge matches, and the profit
matches to the cent; the controller's own ledger books the same slot rewards.
"""

from __future__ import annotations

import csv
from pathlib import Path

from controller.core.cadence import FIVE_MINUTES
from controller.core.profiles import get_profile
from controller.core.slots import SLOT_S
from controller.core.timestamps import parse_iso_utc
from controller.model.bundle import read_manifest
from controller.price_files import load_print_file, save_print_file
from simulator.evaluation import evaluate as ev
from simulator.evaluation.evaluate_slots import evaluate_slots
from simulator.shared_data import REPO_ROOT
from tests.conftest import Broker
from tests.replay_run import assert_live_is_offline, replay_through_controller

HISTORY_HOURS = 48
REPLAY_DAYS = 2
DEFAULT_MODEL = REPO_ROOT / "models" / "default"
FIRST_DAY_UTC = parse_iso_utc("2024-07-01T05:00:00Z")  # Chicago midnight: the test period


def test_5_minute_model_live_matches_offline_slot_by_slot(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from controller.adapters.comed.archive import import_raw_export

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    all_prints = load_print_file(imported.five_minute_path)
    bundle = DEFAULT_MODEL
    profile = get_profile(read_manifest(bundle).profile)
    assert profile.cadence == FIVE_MINUTES  # the default decides slots: this test is its proof

    replay_start = FIRST_DAY_UTC - HISTORY_HOURS * 3600
    prints = all_prints.hours_between(
        replay_start, replay_start + (HISTORY_HOURS + REPLAY_DAYS * 24) * 3600
    )
    path = tmp_path / "prints.csv"
    save_print_file(path, prints)
    # no [schedule] cadence: the daemon takes the bundle's
    summary = replay_through_controller(tmp_path, mosquitto, bundle, path, comed_da_2024_csv)

    slots = REPLAY_DAYS * 24 * 12
    assert (summary["slots"], summary["missed_slots"]) == (slots, 0)
    assert (summary["hours"], summary["missed_hours"]) == (REPLAY_DAYS * 24, 0)
    report = evaluate_slots([path], ev.load_models([bundle], profile), profile, [comed_da_2024_csv])
    (entry,) = report.series
    assert entry.hours == REPLAY_DAYS * 24
    offline = report.slot_rollouts[(entry.name, read_manifest(bundle).name)]
    live_actions, booked = assert_live_is_offline(
        tmp_path, summary, offline, entry.optimum_usd, SLOT_S
    )
    assert len(set(live_actions)) == 3  # two days exercise every action
    # the controller books a slot once its hour has settled (an hour after its last print was
    # due): every hour's but the last two
    assert len(booked) == slots - 24


def test_a_comed_outage_at_5_minutes_idles_its_slots_and_recovers(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    """A 5-minute fault row: the replay's ComEd stand-in answers HTTP 500 for one hour. Each of
    its slots is still decided once (the guardrail's idle once the outage has kept the two
    newest prints away), the next hour is decided by policy again, and every slot before the
    outage is the offline rollout's."""
    from controller.adapters.comed.archive import import_raw_export
    from simulator.faults.schedule import FaultSchedule, FaultSpec

    fault_hour = 17  # 17:00 Chicago on Jul 1, the evening peak
    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    replay_start = FIRST_DAY_UTC - HISTORY_HOURS * 3600
    prints = load_print_file(imported.five_minute_path).hours_between(
        replay_start, replay_start + (HISTORY_HOURS + 24) * 3600
    )
    path = tmp_path / "prints.csv"
    save_print_file(path, prints)
    faults = tmp_path / "faults.json"
    FaultSchedule([FaultSpec("http_500", hour=fault_hour)]).dump(faults)
    summary = replay_through_controller(
        tmp_path, mosquitto, DEFAULT_MODEL, path, comed_da_2024_csv, faults=faults
    )

    assert (summary["slots"], summary["missed_slots"]) == (24 * 12, 0)
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    hour = ledger[fault_hour * 12 : (fault_hour + 1) * 12]
    # slot 0 still knows one of the two newest prints (fetched in the hour before); from slot 1
    # on both are missing, and the guardrail idles
    assert hour[0]["reason"] == "policy"
    assert {(row["action"], row["reason"]) for row in hour[1:]} == {("idle", "stale_prices")}
    assert ledger[(fault_hour + 1) * 12]["reason"] == "policy"
    profile = get_profile(read_manifest(DEFAULT_MODEL).profile)
    models = ev.load_models([DEFAULT_MODEL], profile)
    report = evaluate_slots([path], models, profile, [comed_da_2024_csv])
    (offline,) = report.slot_rollouts.values()
    before = [row["action"] for row in ledger[: fault_hour * 12]]
    assert (
        before
        == [("idle", "charge", "discharge")[a] for a in offline.actions.ravel()][: fault_hour * 12]
    )
