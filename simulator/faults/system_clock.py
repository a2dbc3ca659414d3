"""Restart faults on the system-clock path: the daemon as it runs in a house.

The lockstep fault matrix drives the controller with the replay's simulated clock; these rows
run it with `clock = "system"` — the UTC cron and its start-up run — against a ComEd stand-in
whose "now" is the real now (synthetic prices up to this minute, day-ahead prices published as
ComEd does), a real mosquitto with persistence, and the real wall-clock simulated battery
(`rtp-battery simulator battery`), which publishes its retained state and applies commands.

Rows (each must decide the current hour by policy, exactly once, applied by the battery; with
a 5-minute bundle, whose cadence the daemon follows, the current 5-minute slot):

- `start`: a plain start with a fresh retained battery state on the broker;
- `controller_kill`: the first daemon is SIGKILLed while its first tick waits on ComEd (so it
  has decided nothing), then started again;
- `broker_restart`: the broker is down when the daemon starts and comes back seconds later.

Waits are for real events (a message, a request, a process), each with a deadline.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from controller.core.profiles import get_profile
from controller.core.timestamps import HOUR_S, floor_hour, format_iso_utc
from controller.model.bundle import read_manifest
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.world.comed_api import ComedApiServer, Fault
from simulator.world.embedded_broker import free_port
from simulator.world.replay_api import prints_for_hours
from simulator.world.synthetic import synthetic_day_ahead, synthetic_series

__all__ = [
    "HEADER",
    "PREFIX",
    "ROWS",
    "Holdable",
    "Watcher",
    "run_system_clock_row",
    "spawn",
    "stand_in",
    "stop_process",
    "write_config",
]

SITE = "sysclock"
PREFIX = f"rtp-battery/{SITE}"
ROWS = ("start", "controller_kill", "broker_restart")
HISTORY_HOURS = 72
"""Prices served before the current hour (the observation needs 48)."""


@dataclass
class SystemClockResult:
    """What one row recorded: the decision records and what the battery applied."""

    name: str
    hour_start_utc: int
    decisions: list[dict[str, Any]]
    applied_ids: list[str]
    controller_exit: int | None
    wall_s: float
    controller_starts: int

    def hour_decisions(self) -> list[dict[str, Any]]:
        """Distinct decisions for the row's hour (by decision id)."""
        hour = format_iso_utc(self.hour_start_utc)
        by_id = {d["decision_id"]: d for d in self.decisions if d["hour_start_utc"] == hour}
        return list(by_id.values())

    def reason(self) -> str:
        """The hour's decision reason ("none" if it was never decided)."""
        decided = self.hour_decisions()
        return decided[0]["reason"] if len(decided) == 1 else ("none" if not decided else "many")

    def duplicates(self) -> int:
        """More than one decision for the hour."""
        return max(0, len(self.hour_decisions()) - 1)

    def lost(self) -> int:
        """Decisions the battery never applied."""
        return sum(1 for d in self.hour_decisions() if d["decision_id"] not in self.applied_ids)

    def row(self) -> str:
        """One Markdown row for the fault table."""
        return (
            f"| system clock: {self.name} | {len(self.hour_decisions())}/1 | {self.reason()} | "
            f"{self.duplicates()} | {self.lost()} | {self.controller_starts} | "
            f"{self.wall_s:.0f} |"
        )


HEADER = (
    "| fault (system clock) | hour decided | reason | duplicates | lost | controller starts | "
    "wall s |\n|---|---|---|---|---|---|---|"
)


@dataclass
class Watcher:
    """Records decision records, the owner's mode and the battery's applied decision ids."""

    broker: MosquittoBroker
    decisions: list[dict[str, Any]] = field(default_factory=list)
    applied: list[str] = field(default_factory=list)
    modes: list[dict[str, Any]] = field(default_factory=list)
    """`…/controller/mode` payloads (the owner's mode), in arrival order."""
    states: int = 0
    arrived_utc: list[float] = field(default_factory=list)
    """When each of `decisions` arrived (wall clock), index for index."""
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"watch-{free_port()}")
        self.client.on_connect = lambda c, u, f, rc, p: c.subscribe(
            [
                (f"{PREFIX}/controller/decision", 1),
                (f"{PREFIX}/battery/state", 1),
                (f"{PREFIX}/controller/mode", 1),
            ]
        )
        self.client.on_message = self._on_message
        self.client.reconnect_delay_set(1, 1)
        self.client.connect_async(self.broker.host, self.broker.port)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, message: mqtt.MQTTMessage) -> None:
        try:  # the hostile rows (live_attacks.py) publish garbage on the state topic too
            data = json.loads(bytes(message.payload) or b"{}")
        except ValueError:
            return
        if not isinstance(data, dict):
            return
        with self.lock:
            if message.topic.endswith("/decision"):
                self.decisions.append(data)
                self.arrived_utc.append(time.time())
                return
            if message.topic.endswith("/mode"):
                self.modes.append(data)
                return
            self.states += 1
            if data.get("applied_decision_id"):
                self.applied.append(data["applied_decision_id"])

    def wait(self, predicate: Any, timeout_s: float, what: str) -> None:
        """Until `predicate(self)` holds; TimeoutError naming `what` after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self.lock:
                if predicate(self):
                    return
            if time.monotonic() > deadline:
                raise TimeoutError(f"timed out after {timeout_s} s waiting for {what}")
            time.sleep(0.05)

    def stop(self) -> None:
        """Disconnect."""
        self.client.disconnect()
        self.client.loop_stop()


class Holdable:
    """A ComEd fault hook that can hang every request until released (a hung ComEd)."""

    def __init__(self) -> None:
        self.hold = threading.Event()
        self.requests_while_held = 0

    def __call__(self, params: dict[str, str]) -> Fault | None:
        """A 30 s 503 while held, else no fault."""
        if not self.hold.is_set():
            return None
        self.requests_while_held += 1
        return Fault(status=503, body="", delay_s=30.0)


def write_config(work: Path, broker: MosquittoBroker, api: ComedApiServer, model: Path) -> Path:
    """No `[schedule] cadence`: the daemon follows the bundle's, as an owner's would."""
    config = work / "controller.toml"
    config.write_text(
        f'site_id = "{SITE}"\nstate_dir = "{work / "state"}"\nclock = "system"\n'
        f'log_level = "INFO"\n'
        f'[mqtt]\nhost = "{broker.host}"\nport = {broker.port}\n'
        f'[comed]\nbase_url = "{api.base_url}"\nbackoff_s = 0\nmax_attempts = 1\n'
        f"read_timeout_s = 5\n"
        f'[policy]\nmodel_dir = "{model}"\n'
        f"[metrics]\nport = {free_port()}\n"
    )
    return config


def spawn(args: list[str], log_path: Path) -> subprocess.Popen[bytes]:
    """`rtp-battery ARGS` as a process, its output appended to `log_path`."""
    log = log_path.open("ab")
    return subprocess.Popen(
        [sys.executable, "-m", "controller.cli", *args],
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def stand_in(now_utc: float, hook: Holdable) -> ComedApiServer:
    """Synthetic prints up to the real now and the day-ahead prices around it."""
    hour = floor_hour(int(now_utc))
    series = synthetic_series(hour - HISTORY_HOURS * HOUR_S, HISTORY_HOURS + 2, seed=11)
    day_ahead = synthetic_day_ahead(hour - 2 * 24 * HOUR_S, 5 * 24)
    return ComedApiServer(prints_for_hours(series), fault=hook, day_ahead=day_ahead).start()


def run_system_clock_row(name: str, work: Path, model_dir: Path) -> SystemClockResult:
    """Run one row (see the module docstring) and collect what each side saw; a 5-minute
    bundle makes the row watch the current 5-minute slot instead of the hour."""
    if name not in ROWS:
        raise ValueError(f"unknown system-clock row {name!r}; choose one of {ROWS}")
    work.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    hook = Holdable()
    api = stand_in(time.time(), hook)
    broker = MosquittoBroker.start_in(work / "broker", persistence=True)
    watcher = Watcher(broker)
    config = write_config(work, broker, api, model_dir)
    cadence = get_profile(read_manifest(model_dir).profile).cadence
    step_s = cadence.step_s
    battery = _spawn_battery(config, work)
    controller: subprocess.Popen[bytes] | None = None
    starts = 0
    try:
        watcher.wait(lambda w: w.client.is_connected(), 10, "watcher connected")
        # the set-up: a fresh retained battery state is on the broker before the start
        watcher.wait(lambda w: w.states > 0, 30, "the battery's first retained state")
        moment = int(time.time())
        hour = moment - moment % step_s  # the hour, or the 5-minute slot, the daemon starts in
        controller, starts = _start_controller(name, config, work, hook, broker)
        if name == "broker_restart":
            time.sleep(3.0)  # the outage itself: the daemon starts while the broker is down
            broker.start()
        # a start past the step's end would decide the next one: watch the one we started in
        watcher.wait(
            lambda w: _has_decided(w, hour) or time.time() >= hour + step_s,
            90,
            "the hour's decision",
        )
        if step_s < HOUR_S and not _has_decided(watcher, hour):
            hour += step_s  # a 5-minute slot can end during start-up: judge the next one
            watcher.wait(lambda w: _has_decided(w, hour), step_s + 60, "the next slot's decision")
        decided = [d["decision_id"] for d in watcher.decisions]
        watcher.wait(lambda w: set(decided) <= set(w.applied), 30, "the battery applying it")
    except TimeoutError:
        pass  # the result shows what was missing
    finally:
        exit_code = stop_process(controller)
        stop_process(battery)
        watcher.stop()
        broker.stop()
        api.stop()
    return SystemClockResult(
        name,
        hour,
        list(watcher.decisions),
        list(watcher.applied),
        exit_code,
        time.monotonic() - started,
        starts,
    )


def _spawn_battery(config: Path, work: Path) -> subprocess.Popen[bytes]:
    """The wall-clock simulated battery on the row's broker, its state under `work`."""
    battery_args = ["simulator", "battery", "--config", str(config)]
    battery_args += ["--state-dir", str(work / "battery"), "--metrics-port", "0"]
    return spawn(battery_args, work / "battery.log")


def _start_controller(
    name: str, config: Path, work: Path, hook: Holdable, broker: MosquittoBroker
) -> tuple[subprocess.Popen[bytes], int]:
    """The daemon as row `name` starts it — after a first one killed mid-tick, or with the
    broker down (the caller brings it back) — and how many daemons were started."""
    run_args = ["controller", "run", "--config", str(config)]
    starts = 0
    if name == "controller_kill":
        _start_and_kill_while_ticking(run_args, work, hook)
        starts += 1
    if name == "broker_restart":
        broker.stop()
    return spawn(run_args, work / "controller.log"), starts + 1


def _has_decided(watcher: Watcher, step_start_utc: int) -> bool:
    """A decision record for the step starting at `step_start_utc` has arrived."""
    step = format_iso_utc(step_start_utc)
    return any(d["hour_start_utc"] == step for d in watcher.decisions)


def _start_and_kill_while_ticking(run_args: list[str], work: Path, hook: Holdable) -> None:
    """A daemon whose first tick hangs on ComEd is SIGKILLed: it has decided nothing."""
    hook.hold.set()
    first = spawn(run_args, work / "controller.log")
    deadline = time.monotonic() + 60
    while hook.requests_while_held == 0:  # its first tick is waiting on ComEd
        if time.monotonic() > deadline or first.poll() is not None:
            raise RuntimeError(f"first controller never asked ComEd; see {work}")
        time.sleep(0.05)
    first.kill()
    first.wait(10)
    hook.hold.clear()


def stop_process(process: subprocess.Popen[bytes] | None) -> int | None:
    """SIGTERM, then its exit code (SIGKILL and None after 30 s)."""
    if process is None:
        return None
    if process.poll() is None:
        process.send_signal(signal.SIGTERM)
    try:
        return process.wait(30)
    except subprocess.TimeoutExpired:
        process.kill()
        return None
