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
from controller.price_files import load_print_file, save_print_file
from simulator.evaluation import evaluate as ev
from simulator.evaluation.evaluate_slots import evaluate_slots
from simulator.training.slot_agents import slot_run_from_files, train_slot_agent
from tests.conftest import Broker
from tests.replay_run import assert_live_is_offline, replay_through_controller

HISTORY_HOURS = 48
TRAIN_FIRST_DAY_UTC = parse_iso_utc("2024-06-25T05:00:00Z")  # Chicago midnight
TEST_DAY_UTC = parse_iso_utc("2024-07-01T05:00:00Z")


def _cut(prints_path: Path, first_day_utc: int, days: int, out: Path) -> Path:
    prints = load_print_file(prints_path)
    start = first_day_utc - HISTORY_HOURS * 3600
    save_print_file(out, prints.hours_between(start, start + (HISTORY_HOURS + 24 * days) * 3600))
    return out


def _train_bundle(tmp_path: Path, prints_path: Path, day_ahead: Path) -> Path:
    """A real `da15-fit` bundle: one day to train on, the next to choose the checkpoint."""
    train_path = _cut(prints_path, TRAIN_FIRST_DAY_UTC, 2, tmp_path / "train.csv")
    validate_from = "2024-06-26T05:00:00Z"
    run = slot_run_from_files(
        "da15-fit",
        train_path,
        day_ahead,
        (validate_from, None),
        seed=0,
        steps=400,
        eval_every=200,
        learning_rate=1e-4,
    )
    bundle = tmp_path / "da15"
    train_slot_agent(run, bundle, name="da15-test")
    return bundle


def test_a_15_minute_model_live_matches_offline_step_by_step(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from controller.adapters.comed.archive import import_raw_export

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    bundle = _train_bundle(tmp_path, imported.five_minute_path, comed_da_2024_csv)
    profile = get_profile(read_manifest(bundle).profile)
    assert profile.cadence == FIFTEEN_MINUTES
    path = _cut(imported.five_minute_path, TEST_DAY_UTC, 1, tmp_path / "prints.csv")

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
