"""An `sdp_mpc`-hinted bundle (`da5-sdp`) live == offline, slot by slot, on real prints.

The bundle carries its deviation model (`deviation_model.npz`, fitted on its training day
only); the daemon loads it with the network and plans each slot's hint on it with the
stochastic DP (core/sdp.py), the offline evaluation on the same file. A real bundle is trained
here on one June day of ComEd's real prints and chosen on the next (a short run: the test
proves the plumbing, not the policy); then one July day it never saw is replayed in 5-minute
lockstep through the real controller process and the real replay process — mosquitto, HTTP
on 127.0.0.1, the ComEd stand-in revealing each print a publication delay after its interval
ends. The battery applies exactly the offline rollout's actions, with its charges and its
profit to the cent, and the ledger books the replay's rewards under the policy's and the
deviation model's versions.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from controller.core.cadence import FIVE_MINUTES
from controller.core.profiles import get_profile
from controller.core.timestamps import parse_iso_utc
from controller.model.bundle import read_manifest
from simulator.evaluation import evaluate as ev
from simulator.evaluation.evaluate_slots import evaluate_slots
from tests.conftest import Broker
from tests.replay_run import (
    assert_live_is_offline,
    cut_days,
    replay_through_controller,
    train_day_bundle,
)

TRAIN_FIRST_DAY_UTC = parse_iso_utc("2024-06-25T05:00:00Z")  # Chicago midnight
TEST_DAY_UTC = parse_iso_utc("2024-07-01T05:00:00Z")


def test_an_sdp_hinted_bundle_live_matches_offline_slot_by_slot(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from controller.adapters.comed.archive import import_raw_export

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    bundle = train_day_bundle(
        "da5-sdp", tmp_path, imported.five_minute_path, comed_da_2024_csv, TRAIN_FIRST_DAY_UTC
    )
    manifest = read_manifest(bundle)
    assert manifest.deviation_model is not None  # fitted on the training day, in the bundle
    assert manifest.deviation_model.fitted_end_utc == "2024-06-26T05:00:00Z"
    profile = get_profile(manifest.profile)
    path = cut_days(imported.five_minute_path, TEST_DAY_UTC, 1, tmp_path / "prints.csv")

    summary = replay_through_controller(tmp_path, mosquitto, bundle, path, comed_da_2024_csv)

    slots = 24 * FIVE_MINUTES.steps_per_hour
    assert (summary["slots"], summary["missed_slots"]) == (slots, 0)
    report = evaluate_slots([path], ev.load_models([bundle], profile), profile, [comed_da_2024_csv])
    (entry,) = report.series
    offline = report.slot_rollouts[(entry.name, manifest.name)]
    assert f"sdp_mpc ({manifest.name}'s model)" in {e.name for e in entry.entries}
    live_actions, booked = assert_live_is_offline(
        tmp_path, summary, offline, entry.optimum_usd, FIVE_MINUTES.step_s
    )
    assert len(set(live_actions)) > 1  # the policy moves the battery, not only idles it
    assert len(booked) == slots - 2 * FIVE_MINUTES.steps_per_hour  # the last two hours wait
    with sqlite3.connect(tmp_path / "controller" / "ledger.sqlite3") as db:
        model_ids = {row[0] for row in db.execute("SELECT DISTINCT model_id FROM decisions")}
    version = (
        f"da5-sdp-test@{manifest.policy_sha256[:12]}+dev{manifest.deviation_model.sha256[:12]}"
    )
    assert model_ids == {version}  # the ledger records the policy and the model that planned
