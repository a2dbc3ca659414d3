"""Retrain and promote end to end (issue 13, part 3), against the replay's ComEd stand-in.

One controller daemon (lockstep clock, mosquitto, SQLite, real bundles) serves
`policy.model_dir` = a symlink under its state dir. Three replays of a synthetic market run
through it; between them `rtp-battery retrain` (a real process) fetches 21 days from a ComEd
stand-in, trains a candidate with the running bundle's profile and scores both:

1. it promotes (margin $1000: any candidate passes) — the link switches, the daemon reloads
   through the configured reload command (SIGHUP), and the next replay's hours are all
   decided, by the candidate;
2. it refuses (margin −$1000: no candidate can pass) — the link stays and the candidate's
   directory is gone;
3. `--rollback` serves the first bundle again, and the last replay is decided by it.

The margins only force the branch; `test_the_comparison_and_the_margin` checks the rule on
numbers. Waits are for real events (a metric, a process), each with a deadline.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest

from controller.core.prints import hour_of_print
from controller.core.timestamps import CHICAGO, HOUR_S, format_iso_utc
from controller.model.bundle import read_manifest
from controller.price_files import save_price_file
from controller.stores.bundles import BundleSlot, BundleSlotError
from simulator.evaluation.retrain import should_promote
from simulator.faults.system_clock import spawn, stop_process
from simulator.shared_data import REPO_ROOT
from simulator.world.comed_api import ComedApiServer
from simulator.world.replay_api import prints_for_hours
from simulator.world.synthetic import synthetic_day_ahead, synthetic_series
from tests.conftest import Broker, free_port, metric_lines, run_cli, wait_until
from tests.replay_run import replay_controller_config

START = int(datetime(2024, 5, 1, tzinfo=CHICAGO).timestamp())
DAYS = 30
RETRAIN_AT = START + 25 * 24 * HOUR_S  # after day 24: the retrain's "now"


def _market(tmp_path: Path) -> tuple[Path, Path, Any, Any]:
    series = synthetic_series(START, DAYS * 24, seed=5)
    day_ahead = synthetic_day_ahead(START, DAYS * 24)
    prices, da = tmp_path / "prices.csv", tmp_path / "day_ahead.csv"
    save_price_file(prices, series, 6)
    save_price_file(da, day_ahead, 6)
    return prices, da, series, day_ahead


def _day(k: int) -> str:
    return format_iso_utc(START + k * 24 * HOUR_S)


def _replay(
    config: Path, prices: Path, day_ahead: Path, api_port: int, days: tuple[int, int], out: Path
) -> dict[str, Any]:
    replay = run_cli(
        "simulator", "replay", "--prices", str(prices), "--day-ahead", str(day_ahead),
        "--config", str(config), "--summary", str(out), "--http-port", str(api_port),
        "--start", _day(days[0]), "--end", _day(days[1]), "--no-progress",
        "--hour-timeout-s", "20",
    )  # fmt: skip
    _, err = replay.communicate(timeout=300)
    assert replay.returncode == 0, err
    summary: dict[str, Any] = json.loads(out.read_text())
    return summary


def _retrain(config: Path, *extra: str) -> dict[str, Any]:
    done = subprocess.run(
        [sys.executable, "-m", "controller.cli", "retrain", "--config", str(config),
         "--now", format_iso_utc(RETRAIN_AT), "--no-progress", *extra],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    summary: dict[str, Any] = json.loads(done.stdout)
    return summary


def _served_model(metrics_port: int) -> str | None:
    try:
        lines = metric_lines(metrics_port, "rtp_battery_model_info{")
    except OSError:
        return None
    return lines[0].split('model_id="')[1].split('"')[0] if lines else None


def _await_model(metrics_port: int, model_id: str) -> None:
    wait_until(
        lambda: _served_model(metrics_port) == model_id, 60, f"the daemon serving {model_id}"
    )


def _models_between(ledger: Path, first: int, last: int) -> set[str]:
    import sqlite3

    conn = sqlite3.connect(ledger)
    try:
        rows = conn.execute(
            "SELECT model_id, COUNT(*) FROM decisions WHERE slot_start_utc >= ? AND "
            "slot_start_utc < ? GROUP BY model_id",
            (START + first * 24 * HOUR_S, START + last * 24 * HOUR_S),
        ).fetchall()
    finally:
        conn.close()
    assert sum(n for _, n in rows) == (last - first) * 24  # every hour decided: none missed
    return {model for model, _ in rows}


def _model_id(bundle: Path) -> str:
    manifest = read_manifest(bundle)
    return f"{manifest.name}@{manifest.policy_sha256[:12]}"


@dataclass
class _House:
    """The daemon's config and the retrain's (same state dir, its own ComEd stand-in)."""

    config: Path
    retrain_config: Path
    stand_in: ComedApiServer
    pidfile: Path
    api_port: int
    metrics_port: int
    state: Path
    initial: Path


def _house(
    tmp_path: Path, mosquitto: Broker, series: Any, da_series: Any, bundle: str = "da-hourly"
) -> _House:
    state = tmp_path / "controller"
    (state / "bundles").mkdir(parents=True)
    initial = state / "bundles" / "initial"
    shutil.copytree(REPO_ROOT / "models" / bundle, initial)
    (state / "model").symlink_to("bundles/initial")
    api_port, metrics_port = free_port(), free_port()
    config = replay_controller_config(tmp_path, mosquitto, api_port, state / "model")
    pidfile = tmp_path / "controller.pid"
    reload_command = json.dumps(["sh", "-c", f"kill -HUP $(cat {pidfile})"])
    text = config.read_text().replace(
        "[metrics]\nenabled = false\n", f"[metrics]\nport = {metrics_port}\n"
    )
    config.write_text(text)
    stand_in = ComedApiServer(
        prints_for_hours(series), now_utc=lambda: float(RETRAIN_AT), day_ahead=da_series
    ).start()
    retrain_config = tmp_path / "retrain.toml"
    retrain_config.write_text(
        text.replace(f"http://127.0.0.1:{api_port}/api", stand_in.base_url)
        + "[retrain]\nhistory_days = 21\nevaluation_days = 3\nvalidation_days = 3\n"
        f"steps = 3000\nmargin_usd = 1000\nreload_command = {reload_command}\n"
    )
    return _House(config, retrain_config, stand_in, pidfile, api_port, metrics_port, state, initial)


@pytest.mark.slow
def test_retrain_promotes_reloads_refuses_and_rolls_back(tmp_path: Path, mosquitto: Broker) -> None:
    prices, day_ahead, series, da_series = _market(tmp_path)
    h = _house(tmp_path, mosquitto, series, da_series)
    config, retrain_config, state, initial = h.config, h.retrain_config, h.state, h.initial
    api_port, metrics_port = h.api_port, h.metrics_port
    controller = spawn(["controller", "run", "--config", str(config)], tmp_path / "ctl.log")
    h.pidfile.write_text(str(controller.pid))
    try:
        first = _replay(config, prices, day_ahead, api_port, (22, 25), tmp_path / "r1.json")
        assert first["missed_hours"] == 0

        promoted = _retrain(retrain_config)
        candidate = Path(promoted["candidate_bundle"])
        assert promoted["action"] == "promoted" and promoted["reload"] == "ok", promoted
        assert (state / "model").resolve() == candidate and candidate.parent == state / "bundles"
        assert (state / "model.previous").resolve() == initial
        assert promoted["periods"]["evaluate_from"] == _day(22)
        scores = (promoted["running_usd"], promoted["candidate_usd"])
        assert promoted["perfect_foresight_usd"] >= max(scores) > 0  # real rollouts, scored
        assert read_manifest(candidate).training_series.end_utc <= _day(22)  # never saw them
        _await_model(metrics_port, _model_id(candidate))
        second = _replay(config, prices, day_ahead, api_port, (25, 27), tmp_path / "r2.json")
        assert second["missed_hours"] == 0

        retrain_config.write_text(retrain_config.read_text().replace(
            "margin_usd = 1000", "margin_usd = -1000"))  # fmt: skip
        refused = _retrain(retrain_config)
        assert refused["action"] == "refused" and refused["reload"] == "not run", refused
        assert not Path(refused["candidate_bundle"]).exists()
        assert (state / "model").resolve() == candidate  # unchanged

        back = _retrain(retrain_config, "--rollback")
        assert back["action"] == "rolled_back" and back["reload"] == "ok", back
        assert (state / "model").resolve() == initial
        _await_model(metrics_port, _model_id(initial))
        third = _replay(config, prices, day_ahead, api_port, (27, 28), tmp_path / "r3.json")
        assert third["missed_hours"] == 0
    finally:
        stop_process(controller)
        h.stand_in.stop()
    ledger = state / "ledger.sqlite3"
    assert _models_between(ledger, 22, 25) == {_model_id(initial)}
    assert _models_between(ledger, 25, 27) == {_model_id(candidate)}
    assert _models_between(ledger, 27, 28) == {_model_id(initial)}
    last = json.loads((state / "retrain" / "last.json").read_text())
    assert last["action"] == "rolled_back"


def _retrain_with_outage(
    tmp_path: Path, mosquitto: Broker, first_missing_utc: int, hours: int, bundle: str = "da-hourly"
) -> tuple[subprocess.CompletedProcess[str], _House]:
    """A retrain of `bundle` whose ComEd stand-in has no print for `hours` hours (reload off,
    any candidate promoted)."""
    _, _, series, da_series = _market(tmp_path)
    missing = range(first_missing_utc, first_missing_utc + hours * HOUR_S)
    h = _house(tmp_path, mosquitto, series, da_series, bundle)
    h.stand_in.stop()
    served = [p for p in prints_for_hours(series) if hour_of_print(p.epoch_s) not in missing]
    stand_in = ComedApiServer(served, now_utc=lambda: float(RETRAIN_AT), day_ahead=da_series)
    stand_in.start()
    text = h.retrain_config.read_text().replace(h.stand_in.base_url, stand_in.base_url)
    h.retrain_config.write_text(text.split("reload_command =")[0] + "reload_command = []\n")
    try:
        done = subprocess.run(
            [sys.executable, "-m", "controller.cli", "retrain", "--config",
             str(h.retrain_config), "--now", format_iso_utc(RETRAIN_AT), "--no-progress"],
            capture_output=True, text=True, timeout=600, check=False,
        )  # fmt: skip
    finally:
        stand_in.stop()
    return done, h


@pytest.mark.slow
@pytest.mark.parametrize("bundle", ["da-hourly", "default"])  # the hourly and the 5-minute path
def test_a_short_outage_is_interpolated_and_listed(
    tmp_path: Path, mosquitto: Broker, bundle: str
) -> None:
    outage = START + 10 * 24 * HOUR_S + 3 * HOUR_S  # two hours on a training day
    done, h = _retrain_with_outage(tmp_path, mosquitto, outage, hours=2, bundle=bundle)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads(done.stdout)
    assert summary["filled_hours"] == [format_iso_utc(outage), format_iso_utc(outage + HOUR_S)]
    assert summary["action"] == "promoted" and summary["candidate_usd"] is not None
    assert (h.state / "model").resolve() == Path(summary["candidate_bundle"])
    assert "interpolated" in done.stderr


@pytest.mark.parametrize(
    ("outage", "hours"),
    [
        (START + 10 * 24 * HOUR_S + 3 * HOUR_S, 4),  # longer than fill_gap_hours = 3
        # two hours across the first evaluation day's start: filling them would lean the last
        # training hour on an evaluation print, so each side is an edge gap, not filled
        (START + 22 * 24 * HOUR_S - HOUR_S, 2),
    ],
)
def test_an_outage_it_may_not_fill_stops_the_retrain_before_training_saying_what_to_do(
    tmp_path: Path, mosquitto: Broker, outage: int, hours: int
) -> None:
    done, h = _retrain_with_outage(tmp_path, mosquitto, outage, hours)
    assert done.returncode == 2, done.stderr[-3000:]
    assert f"{format_iso_utc(outage)} ({hours} h)" in done.stderr, done.stderr[-3000:]
    assert "fill_gap_hours" in done.stderr
    assert "Traceback" not in done.stderr
    assert (h.state / "model").resolve() == h.initial
    assert sorted(p.name for p in (h.state / "bundles").iterdir()) == ["initial"]


def test_a_model_dir_that_is_not_a_link_is_refused_saying_how(tmp_path: Path) -> None:
    bundle = tmp_path / "bundle"
    bundle.mkdir()
    with pytest.raises(BundleSlotError, match="ln -s bundles/initial"):
        BundleSlot(bundle).check()
    link = tmp_path / "model"
    link.symlink_to("bundle")
    slot = BundleSlot(link)
    slot.check()
    with pytest.raises(BundleSlotError, match="no previous bundle"):
        slot.rollback()


@pytest.mark.parametrize(
    ("candidate", "running", "margin", "promote"),
    [
        (10.0, 10.0, 0.0, True),  # not worse: equal is enough
        (9.99, 10.0, 0.0, False),
        (9.5, 10.0, 0.5, True),  # worse, but within the margin
        (10.4, 10.0, -0.5, False),  # a negative margin asks for a better candidate
        (10.5, 10.0, -0.5, True),
    ],
)
def test_the_comparison_and_the_margin(
    candidate: float, running: float, margin: float, promote: bool
) -> None:
    assert should_promote(candidate, running, margin) is promote


class _HeldFetch:
    """A ComEd fault hook that keeps every request waiting until `release` is set (a real
    event, from the test), so a retrain can be caught inside its run."""

    def __init__(self) -> None:
        self.release = threading.Event()

    def __call__(self, params: dict[str, str]) -> None:
        self.release.wait(300)


def _house_with_hook(
    tmp_path: Path, mosquitto: Broker, fault: Callable[[dict[str, str]], None] | None
) -> _House:
    """`_house` whose ComEd stand-in runs `fault` on each request (reload off)."""
    _, _, series, da_series = _market(tmp_path)
    h = _house(tmp_path, mosquitto, series, da_series)
    h.stand_in.stop()
    stand_in = ComedApiServer(
        prints_for_hours(series), now_utc=lambda: float(RETRAIN_AT), day_ahead=da_series,
        fault=fault,
    ).start()  # fmt: skip
    text = h.retrain_config.read_text().replace(h.stand_in.base_url, stand_in.base_url)
    h.retrain_config.write_text(text.split("reload_command =")[0] + "reload_command = []\n")
    h.stand_in = stand_in
    return h


def _start_retrain(config: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", "retrain", "--config", str(config),
         "--now", format_iso_utc(RETRAIN_AT), "--no-progress", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "RTP_BATTERY_COMED__READ_TIMEOUT_S": "300"},
    )  # fmt: skip


def _bundles(state: Path) -> set[str]:
    return {p.name for p in (state / "bundles").iterdir()}


@pytest.mark.slow
def test_a_second_retrain_meanwhile_is_refused_at_once_naming_the_first(
    tmp_path: Path, mosquitto: Broker
) -> None:
    """Issue 20 item 7: the timer's retrain and a manual one trained into one directory and
    both promoted it, so `model` and `model.previous` named the same bundle."""
    held = _HeldFetch()
    h = _house_with_hook(tmp_path, mosquitto, held)
    first = _start_retrain(h.retrain_config)
    second: subprocess.Popen[str] | None = None
    try:
        wait_until(lambda: len(h.stand_in.requests) > 0, 120, "the first retrain's fetch")
        asked = len(h.stand_in.requests)  # the first waits in its first request
        second = _start_retrain(h.retrain_config)
        wait_until(
            lambda: second.poll() is not None or len(h.stand_in.requests) > asked,
            120,
            "the second retrain to stop or to fetch",
        )
        held.release.set()  # without the lock both would now train and promote
        _, err = second.communicate(timeout=600)
        assert second.returncode == 2, err[-3000:]
        assert f"pid {first.pid}" in err and "another retrain" in err, err[-3000:]
        assert "Traceback" not in err
        assert first.poll() is None  # the holder is not disturbed
    finally:
        held.release.set()
        for proc in (first, second):
            if proc is not None and proc.poll() is None:
                proc.kill()
            if proc is not None:
                proc.communicate(timeout=60)
        h.stand_in.stop()
    assert (h.state / "model").resolve() == h.initial
    assert _bundles(h.state) == {"initial"}  # the first was killed before it made a candidate


@pytest.mark.slow
def test_a_killed_retrains_candidate_is_removed_by_the_next_which_promotes_its_own(
    tmp_path: Path, mosquitto: Broker
) -> None:
    """Issue 20 item 12: a retrain killed while training left its directory for good."""
    h = _house_with_hook(tmp_path, mosquitto, None)
    try:
        killed = _start_retrain(h.retrain_config)
        try:
            wait_until(lambda: len(_bundles(h.state)) > 1, 600, "the candidate's directory")
        finally:
            killed.kill()
            killed.communicate(timeout=60)
        (leftover,) = _bundles(h.state) - {"initial"}
        done = _start_retrain(h.retrain_config)
        out, err = done.communicate(timeout=600)
        assert done.returncode == 0, err[-3000:]
    finally:
        h.stand_in.stop()
    summary = json.loads(out)
    promoted = Path(summary["candidate_bundle"])
    assert summary["action"] == "promoted", summary
    assert _bundles(h.state) == {"initial", promoted.name}, leftover
    assert any(leftover in note for note in summary["notes"]), summary["notes"]
    assert not promoted.name.startswith(".") and read_manifest(promoted).name == promoted.name
    assert (h.state / "model").resolve() == promoted
    assert (h.state / "model.previous").resolve() == h.initial


def test_rolling_back_or_promoting_onto_the_served_bundle_is_refused(tmp_path: Path) -> None:
    """The state two concurrent promotions left: `model.previous` = `model`. `--rollback`
    reported success while serving the same bundle; now it refuses, exit 2."""
    state = tmp_path / "state"
    (state / "bundles").mkdir(parents=True)
    shutil.copytree(REPO_ROOT / "models" / "da-hourly", state / "bundles" / "initial")
    (state / "model").symlink_to("bundles/initial")
    (state / "model.previous").symlink_to("bundles/initial")
    config = tmp_path / "retrain.toml"
    config.write_text(
        f'state_dir = "{state}"\n[policy]\nmodel_dir = "{state / "model"}"\n'
        "[retrain]\nreload_command = []\n"
    )
    done = subprocess.run(
        [sys.executable, "-m", "controller.cli", "retrain", "--config", str(config),
         "--rollback"],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 2, done.stdout + done.stderr
    assert "same bundle" in done.stderr and "Traceback" not in done.stderr, done.stderr
    assert not (state / "retrain" / "last.json").exists()  # nothing reported as done
    slot = BundleSlot(state / "model")
    with pytest.raises(BundleSlotError, match="already served"):
        slot.promote(state / "bundles" / "initial")


def test_candidates_of_one_name_get_directories_of_their_own(tmp_path: Path) -> None:
    link = tmp_path / "model"
    (tmp_path / "bundles" / "initial").mkdir(parents=True)
    link.symlink_to("bundles/initial")
    slot = BundleSlot(link)
    first, second = slot.new_candidate_dir("p-1"), slot.new_candidate_dir("p-1")
    assert first != second and first.is_dir() and second.is_dir()
    assert BundleSlot.final_name(first).startswith("p-1-")
