"""One lockstep replay through the real processes, for the live == offline tests: a controller
(`controller run`, clock = "mqtt") and `simulator replay` over the test's mosquitto and HTTP on
127.0.0.1; returns the replay's summary (checked against what it printed)."""

from __future__ import annotations

import csv
import json
import signal
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from controller.core.intra_hour import SlotRolloutResult
from controller.core.timestamps import parse_iso_utc
from tests.conftest import Broker, controller_config, free_port, run_cli


def replay_controller_config(
    tmp_path: Path,
    broker: Broker,
    api_port: int,
    model: Path,
    cadence: str | None = None,
    extra: str = "",
) -> Path:
    """The controller's TOML for a lockstep replay: the replay's clock and ComEd stand-in,
    `model`, `cadence` when given (by default the daemon follows the bundle's), and `extra`
    TOML tables appended as they are."""
    path = controller_config(
        tmp_path / "controller.toml",
        site_id="e2e",
        state_dir=tmp_path / "controller",
        broker=broker,
        base_url=f"http://127.0.0.1:{api_port}/api",
        model_dir=model,
        top={"clock": "mqtt"},
        comed={"backoff_s": 0},
        **({"schedule": {"cadence": cadence}} if cadence else {}),
    )
    path.write_text(path.read_text() + extra)
    return path


def replay_through_controller(
    tmp_path: Path,
    broker: Broker,
    model: Path,
    prices: Path,
    day_ahead: Path | None,
    cadence: str | None = None,
    faults: Path | None = None,
    extra_config: str = "",
    load: Path | None = None,
) -> dict[str, Any]:
    """Run both processes until the replay ends (with the price-feed faults of a `faults`
    schedule file, simulator/faults/schedule.py); both must exit 0."""
    api_port = free_port()
    config = replay_controller_config(tmp_path, broker, api_port, model, cadence, extra_config)
    controller = run_cli("controller", "run", "--config", str(config))
    extra = ["--day-ahead", str(day_ahead)] if day_ahead else []
    extra += ["--faults", str(faults)] if faults else []
    extra += ["--load", str(load)] if load else []
    try:
        replay = run_cli(
            "simulator",
            "replay",
            "--prices",
            str(prices),
            *extra,
            "--config",
            str(config),
            "--summary",
            str(tmp_path / "summary.json"),
            "--http-port",
            str(api_port),
            "--no-progress",
            "--hour-timeout-s",
            "20",
        )
        out, err = replay.communicate(timeout=600)
        assert replay.returncode == 0, err
    finally:
        controller.send_signal(signal.SIGTERM)
        _, controller_err = controller.communicate(timeout=60)
    assert controller.returncode == 0, controller_err
    summary: dict[str, Any] = json.loads((tmp_path / "summary.json").read_text())
    assert summary == {**json.loads(out), "wall_s": summary["wall_s"]}
    return summary


def assert_live_is_offline(
    tmp_path: Path,
    summary: dict[str, Any],
    offline: SlotRolloutResult,
    optimum_usd: float,
    step_s: int,
) -> tuple[list[str], dict[int, float]]:
    """The replayed steps are the offline rollout's, step by step: every step decided by the
    policy, the same actions and charges, the profit to the cent, the same optimum; the
    controller's own ledger holds the same actions at `step_s`, and each reward it booked is
    the replay's. Returns the live actions and the booked rewards by step start."""
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    assert {row["reason"] for row in ledger} == {"policy"}
    assert {row["slot_s"] for row in ledger} == {str(step_s)}
    live_actions = [row["action"] for row in ledger]
    assert live_actions == [("idle", "charge", "discharge")[a] for a in offline.actions.ravel()]
    charges = [float(row["charge_before_kwh"]) for row in ledger]
    assert charges == pytest.approx(list(offline.charge_before_kwh.ravel()), abs=1e-12)
    assert round(summary["profit_usd"], 2) == round(offline.profit_usd, 2)
    assert summary["optimum_usd"] == pytest.approx(optimum_usd, abs=1e-9)
    with sqlite3.connect(tmp_path / "controller" / "ledger.sqlite3") as db:
        rows = db.execute(
            "SELECT slot_start_utc, action, slot_s, reward_cents FROM decisions "
            "ORDER BY slot_start_utc"
        ).fetchall()
    assert [action for _, action, _, _ in rows] == live_actions
    assert {slot_s for _, _, slot_s, _ in rows} == {step_s}
    assert [start % step_s for start, _, _, _ in rows] == [0] * len(rows)
    replayed = {parse_iso_utc(r["hour_start_utc"]): float(r["reward_cents"]) for r in ledger}
    booked = {start: reward for start, _, _, reward in rows if reward is not None}
    for start, reward in booked.items():
        assert reward == pytest.approx(replayed[start], abs=1e-9)
    return live_actions, booked


HISTORY_HOURS = 48


def cut_days(prints_path: Path, first_day_utc: int, days: int, out: Path) -> Path:
    """`days` whole days of a 5-minute file from `first_day_utc`, with the 48 hours before."""
    from controller.price_files import load_print_file, save_print_file

    prints = load_print_file(prints_path)
    start = first_day_utc - HISTORY_HOURS * 3600
    save_print_file(out, prints.hours_between(start, start + (HISTORY_HOURS + 24 * days) * 3600))
    return out


def train_day_bundle(
    profile: str,
    tmp_path: Path,
    prints_path: Path,
    day_ahead: Path,
    first_day_utc: int,
    home_load: Any = None,
) -> Path:
    """A real bundle of `profile` from a short run: the day from `first_day_utc` to train on
    (and fit a deviation model on), the next to choose the checkpoint — the plumbing, not a
    policy."""
    from controller.core.timestamps import format_iso_utc
    from simulator.training.slot_agents import slot_run_from_files, train_slot_agent

    train_path = cut_days(prints_path, first_day_utc, 2, tmp_path / "train.csv")
    run = slot_run_from_files(
        profile,
        train_path,
        day_ahead,
        (format_iso_utc(first_day_utc + 24 * 3600), None),
        seed=0,
        steps=400,
        eval_every=200,
        learning_rate=1e-4,
        home_load=home_load,
    )
    bundle = tmp_path / profile
    train_slot_agent(run, bundle, name=f"{profile}-test")
    return bundle
