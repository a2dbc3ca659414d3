"""End-to-end proof that live == offline at the `5min` cadence.

Two days of ComEd's real 5-minute prints (with PJM's COMED-zone day-ahead prices) replayed in
5-minute lockstep through the real controller process (`schedule.cadence = "5min"`, clock =
"mqtt") and the real replay process, over a real mosquitto and real HTTP — the ComEd stand-in
revealing each print only a publication delay after its interval ends — with a real `da5` SB3
bundle trained here on the days before. Slot by slot the battery applies exactly the actions
of the offline slot rollout (`rtp-battery evaluate`'s), the charge matches, and the profit
matches to the cent; the controller's own ledger books the same slot rewards.
"""

from __future__ import annotations

import csv
import sqlite3
from pathlib import Path

import pytest

from controller.bundle import read_manifest
from controller.core.intra_hour import IntraHourMarket
from controller.core.profiles import get_profile
from controller.core.slots import SLOT_S
from controller.core.timestamps import parse_iso_utc
from controller.price_files import load_price_file, load_print_file, save_print_file
from simulator.evaluation import evaluate as ev
from simulator.evaluation.evaluate_slots import evaluate_slots
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from tests.conftest import Broker
from tests.replay_run import replay_through_controller

HISTORY_HOURS = 48
TRAIN_DAYS = 3
REPLAY_DAYS = 2
PROFILE = get_profile("da5")


def test_5_minute_model_live_matches_offline_slot_by_slot(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from controller.adapters.comed.archive import import_raw_export

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    all_prints = load_print_file(imported.five_minute_path)
    day_ahead = load_price_file(comed_da_2024_csv)
    start = day_ahead.start_utc - HISTORY_HOURS * 3600
    train_end = start + (HISTORY_HOURS + TRAIN_DAYS * 24) * 3600
    training = IntraHourMarket.over_day_ahead(all_prints.hours_between(start, train_end), day_ahead)
    run = SlotAgentRun(
        "da5", training, (48, 48 + 48), (96, 120), seed=1, steps=3000, eval_every=1000
    )
    bundle = tmp_path / "bundle"
    train_slot_agent(run, bundle)
    assert read_manifest(bundle).profile == "da5"

    replay_start = train_end - HISTORY_HOURS * 3600  # history overlaps training; decided hours not
    prints = all_prints.hours_between(
        replay_start, replay_start + (HISTORY_HOURS + REPLAY_DAYS * 24) * 3600
    )
    path = tmp_path / "prints.csv"
    save_print_file(path, prints)
    summary = replay_through_controller(
        tmp_path, mosquitto, bundle, path, comed_da_2024_csv, cadence="5min"
    )

    slots = REPLAY_DAYS * 24 * 12
    assert (summary["slots"], summary["missed_slots"]) == (slots, 0)
    assert (summary["hours"], summary["missed_hours"]) == (REPLAY_DAYS * 24, 0)
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    assert {row["reason"] for row in ledger} == {"policy"}
    assert {row["slot_s"] for row in ledger} == {str(SLOT_S)}

    report = evaluate_slots([path], ev.load_models([bundle], PROFILE), PROFILE, [comed_da_2024_csv])
    (entry,) = report.series
    assert entry.hours == REPLAY_DAYS * 24
    offline = report.slot_rollouts[(entry.name, read_manifest(bundle).name)]
    live_actions = [row["action"] for row in ledger]
    assert live_actions == [("idle", "charge", "discharge")[a] for a in offline.actions.ravel()]
    assert len(set(live_actions)) == 3  # two days exercise every action
    charges = [float(row["charge_before_kwh"]) for row in ledger]
    assert charges == pytest.approx(list(offline.charge_before_kwh.ravel()), abs=1e-12)
    assert round(summary["profit_usd"], 2) == round(offline.profit_usd, 2)
    assert summary["optimum_usd"] == pytest.approx(entry.optimum_usd, abs=1e-9)

    with sqlite3.connect(tmp_path / "controller" / "ledger.sqlite3") as db:
        rows = db.execute(
            "SELECT slot_start_utc, action, slot_s, reward_cents FROM decisions "
            "ORDER BY slot_start_utc"
        ).fetchall()
    assert [action for _, action, _, _ in rows] == live_actions
    assert {slot_s for _, _, slot_s, _ in rows} == {SLOT_S}
    # the controller books a slot once its hour has settled (an hour after its last print was
    # due): every hour's but the last two
    booked = {start: reward for start, _, _, reward in rows if reward is not None}
    assert len(booked) == slots - 24
    replayed = {parse_iso_utc(r["hour_start_utc"]): float(r["reward_cents"]) for r in ledger}
    for start, reward in booked.items():
        assert reward == pytest.approx(replayed[start], abs=1e-9)
