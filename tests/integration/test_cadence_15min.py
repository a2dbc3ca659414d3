"""The step is data: a 15-minute cadence (3 prints a step) live == offline on real prints.

No line of the loop, the replay or the offline evaluation names 15 minutes: the profile
`da15-fit` says so (core/cadence.py). A real DQN bundle of it is trained here on two June days
of ComEd's real prints (a short run of the fast trainer: the test proves the plumbing, not the
policy), then one July day it never saw is replayed in lockstep through the real controller
process and the real replay process — mosquitto, HTTP on 127.0.0.1, the ComEd stand-in
revealing each print a publication delay after its interval ends. Step by step the battery
applies exactly the actions of the offline 15-minute rollout (`rtp-battery evaluate`'s), with
the same charges and the same profit to the cent, and the controller's ledger holds 15-minute
steps whose booked rewards are the replay's.
"""

from __future__ import annotations

from pathlib import Path

from controller.core.cadence import FIFTEEN_MINUTES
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


def test_a_15_minute_model_live_matches_offline_step_by_step(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from controller.adapters.comed.archive import import_raw_export

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    bundle = train_day_bundle(
        "da15-fit", tmp_path, imported.five_minute_path, comed_da_2024_csv, TRAIN_FIRST_DAY_UTC
    )
    profile = get_profile(read_manifest(bundle).profile)
    assert profile.cadence == FIFTEEN_MINUTES
    path = cut_days(imported.five_minute_path, TEST_DAY_UTC, 1, tmp_path / "prints.csv")

    summary = replay_through_controller(tmp_path, mosquitto, bundle, path, comed_da_2024_csv)

    steps = 24 * FIFTEEN_MINUTES.steps_per_hour
    assert (summary["slots"], summary["missed_slots"]) == (steps, 0)
    report = evaluate_slots([path], ev.load_models([bundle], profile), profile, [comed_da_2024_csv])
    (entry,) = report.series
    offline = report.slot_rollouts[(entry.name, read_manifest(bundle).name)]
    assert offline.actions.shape == (24, 4)
    live_actions, booked = assert_live_is_offline(
        tmp_path, summary, offline, entry.optimum_usd, FIFTEEN_MINUTES.step_s
    )
    assert len(set(live_actions)) > 1  # the policy moves the battery, not only idles it
    assert len(booked) == steps - 2 * FIFTEEN_MINUTES.steps_per_hour  # the last two hours wait
