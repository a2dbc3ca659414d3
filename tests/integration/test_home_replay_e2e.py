"""Behind the meter, live == offline: a `da5-home` bundle decides every 5-minute slot on the
home's metered load that the simulated Powerwall reports, slot by slot as the offline rollout.

A real bundle is trained on one June day of ComEd's real prints with the synthetic household
(the plumbing, not the policy); one July day it never saw is replayed in 5-minute lockstep
through the real controller and replay processes (mosquitto, HTTP on 127.0.0.1). The replay's
battery sits in the household: each command is carried out within export "none" on that
slot's net load, and every state reports the last two hours of 5-minute meter reads. The
daemon stores them, decides on them (the row's load features, the home `nowcast_mpc`'s hint),
and books each slot's reward once its interval is reported. The battery applies exactly the
actions of the offline rollout that knows the same load (the two hours before the day, then
every interval up to the slot), with the same charges and profit to the cent; its meter never
exports, and the ledger's rewards are the replay's.
"""

from __future__ import annotations

import csv
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from controller.core.home import HomeBattery
from controller.core.home_rollout import HomeMarket, HomeRolloutResult, home_rollout
from controller.core.intra_hour import IntraHourMarket
from controller.core.profiles import get_profile
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.timestamps import parse_iso_utc
from controller.home_files import save_home_file
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import load_day_ahead_file, load_print_file
from simulator.training.home_table import home_policy_decide
from simulator.world.household import DEFAULT_HOUSEHOLD, synthesize_household
from tests.conftest import Broker
from tests.replay_run import cut_days, replay_through_controller, train_day_bundle

TRAIN_FIRST_DAY_UTC = parse_iso_utc("2024-06-25T05:00:00Z")  # Chicago midnight
TEST_DAY_UTC = parse_iso_utc("2024-07-01T05:00:00Z")
REPORTED_S = 2 * 3600  # the state carries the last two hours of reads


def test_a_home_bundle_live_matches_offline_on_the_reported_load(
    tmp_path: Path, mosquitto: Broker, comed_raw_2024: Path, comed_da_2024_csv: Path
) -> None:
    from controller.adapters.comed.archive import import_raw_export

    imported = import_raw_export(comed_raw_2024, tmp_path / "imported")
    load = synthesize_household(
        TRAIN_FIRST_DAY_UTC - 10 * 86_400, TEST_DAY_UTC + 86_400, DEFAULT_HOUSEHOLD, 0, 300
    )
    bundle = train_day_bundle(
        "da5-home", tmp_path, imported.five_minute_path, comed_da_2024_csv,
        TRAIN_FIRST_DAY_UTC, home_load=load,
    )  # fmt: skip
    save_home_file(load, tmp_path / "load.csv")
    path = cut_days(imported.five_minute_path, TEST_DAY_UTC, 1, tmp_path / "prints.csv")

    summary = replay_through_controller(
        tmp_path, mosquitto, bundle, path, comed_da_2024_csv, load=tmp_path / "load.csv"
    )

    assert (summary["slots"], summary["missed_slots"]) == (288, 0)
    offline, battery = _offline(bundle, path, comed_da_2024_csv, tmp_path / "load.csv")
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    actions = [("idle", "charge", "discharge").index(row["action"]) for row in ledger]
    assert actions == list(offline.actions)
    charges = [float(row["charge_before_kwh"]) for row in ledger]
    assert charges == pytest.approx(list(offline.charge_before_kwh), abs=1e-12)
    assert round(summary["profit_usd"], 2) == round(offline.profit_cents / 100, 2)
    assert len(set(actions)) > 1  # the policy moves the battery
    assert (offline.meter_kwh >= -1e-12).all()  # export "none": nothing left the house
    reasons = {row["reason"] for row in ledger}
    assert reasons == {"policy"}  # the load was there for every slot: no stale_home_load
    with sqlite3.connect(tmp_path / "controller" / "ledger.sqlite3") as db:
        booked = dict(
            db.execute(
                "SELECT slot_start_utc, reward_cents FROM decisions WHERE reward_cents IS NOT NULL"
            ).fetchall()
        )
    replayed = {parse_iso_utc(r["hour_start_utc"]): float(r["reward_cents"]) for r in ledger}
    assert len(booked) == 288 - 24  # the last two hours wait for their prints to settle
    for start, reward in booked.items():
        assert reward == pytest.approx(replayed[start], abs=1e-9)
    with sqlite3.connect(tmp_path / "controller" / "home_energy.sqlite3") as db:
        (stored,) = db.execute("SELECT COUNT(*) FROM home_intervals").fetchone()
    assert stored == 24 + 287  # two hours before the day, then every slot's read but the last
    assert battery.rule.export == "none"


def _offline(
    bundle: Path, prints_path: Path, day_ahead_path: Path, load_path: Path
) -> tuple[HomeRolloutResult, HomeBattery]:
    """The offline rollout of the replayed day that knows what the daemon knew."""
    from controller.home_files import load_home_file

    profile = get_profile("da5-home")
    assert profile.slot_observation is not None and profile.home is not None
    load = load_home_file(load_path)
    market = IntraHourMarket.over_day_ahead(
        load_print_file(prints_path), load_day_ahead_file(day_ahead_path)
    )
    first = 48
    home = HomeMarket.over_hours(
        market.billed_cents_per_kwh, market.start_utc, load, profile.cadence, first, market.hours
    )
    history = load.net_kwh(home.start_utc - REPORTED_S, REPORTED_S // 300, 300)
    builder = SlotObservationBuilder(
        profile.slot_observation, profile.battery, profile.cadence, home_rule=profile.home
    )
    policy = Sb3DqnPolicy.load(bundle, profile)
    decide = home_policy_decide(builder, policy.forward, market, home, first, history)
    battery = HomeBattery(profile.battery, profile.home, profile.cadence)
    result = home_rollout(battery, home, decide)
    assert np.isfinite(result.profit_cents)
    return result, battery
