"""Fault harness: the real stack (mosquitto, controller process, replay process) under a
fault schedule, and the invariants measured from what each side recorded.

The replay serves the price-feed faults itself; this harness performs the process faults when
the simulated clock reaches their hour (it watches `…/sim/clock`): broker restart, SIGKILL of
the controller or of the replay (which hosts the battery) followed by a restart, SIGSTOP/SIGCONT
of the controller. Afterwards it reads the controller's SQLite ledger and the replay's ledger
and counts decisions, duplicates, lost and expired commands, stale data used as fresh, and the
recovery time after each price fault.

A process that exits unplanned (a controller that cannot listen on its metrics port, say)
fails the scenario at once with every log's tail, instead of leaving the loop to wait on the
replay until the deadline. Ports come from `free_port`, outside the ephemeral range.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import paho.mqtt.client as mqtt
import requests
from paho.mqtt.enums import CallbackAPIVersion

from controller.core.decision import Decision
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import HOUR_S
from controller.price_files import load_price_file
from controller.stores.ledger import Ledger
from controller.wire.messages import parse_sim_clock
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.faults.schedule import API_FAULTS, DAY_AHEAD_FAULTS, FaultSchedule, FaultSpec
from simulator.world.embedded_broker import free_port
from simulator.world.replay_ledger import HourRecord, LedgerFile

__all__ = ["ScenarioResult", "run_scenario"]

log = logging.getLogger(__name__)
SITE = "faults"
PREFIX = f"rtp-battery/{SITE}"
HISTORY_HOURS = 48
LOG_TAIL_LINES = 25
"""Lines of each process's log that a failed scenario's error carries."""


@dataclass
class ScenarioResult:
    """What one run recorded, and the invariants computed from it."""

    name: str
    schedule: FaultSchedule
    series: HourlyPriceSeries
    replay_rows: list[HourRecord]
    decisions: list[Decision]
    summary: dict[str, Any]
    metrics_text: str
    wall_s: float
    controller_exit: int | None = None
    faults_done: list[str] = field(default_factory=list)

    # -- invariants --------------------------------------------------------------------
    def hours(self) -> int:
        """Hours the replay recorded."""
        return len(self.replay_rows)

    def duplicates(self) -> int:
        """Hours decided or applied more than once, or one decision id applied twice."""
        hours = [r.hour_start_utc for r in self.replay_rows]
        ids = [r.decision_id for r in self.replay_rows if r.decision_id]
        decided = [d.hour_start_utc for d in self.decisions]
        return (
            (len(hours) - len(set(hours)))
            + (len(ids) - len(set(ids)))
            + (len(decided) - len(set(decided)))
        )

    def lost(self) -> int:
        """Hours the controller decided and published, but the battery never applied."""
        by_hour = {r.hour_start_utc: r for r in self.replay_rows}
        return sum(
            1
            for d in self.decisions
            if d.hour_start_utc in by_hour and by_hour[d.hour_start_utc].missed
        )

    def missed(self) -> int:
        """Hours with no applied command at all (battery idled by default)."""
        return sum(r.missed for r in self.replay_rows)

    def expired_refused(self) -> int:
        """Commands refused as expired (none may ever be applied)."""
        return int(self.summary.get("rejected_commands", {}).get("rejected_expired", 0))

    def applied_not_decided(self) -> int:
        """Applied commands that do not match the controller's ledger (must be 0)."""
        by_hour = {d.hour_start_utc: d for d in self.decisions}
        bad = 0
        for row in self.replay_rows:
            if row.missed:
                continue
            decision = by_hour.get(row.hour_start_utc)
            if (
                decision is None
                or decision.decision_id != row.decision_id
                or decision.action.wire_name != row.action
            ):
                bad += 1
        return bad

    def stale_as_fresh(self) -> int:
        """Policy decisions whose inputs were not the true last 48 prices and charge."""
        rows = {r.hour_start_utc: r for r in self.replay_rows}
        bad = 0
        for d in self.decisions:
            if d.reason != "policy":
                continue
            index = self.series.index_of(d.hour_start_utc)
            truth = self.series.prices_cents_per_kwh[index - HISTORY_HOURS : index]
            prices = np.array([np.nan if p is None else p for p in d.prices_cents_per_kwh])
            row = rows.get(d.hour_start_utc)
            if not np.array_equal(prices, truth) or (
                row is not None and row.charge_before_kwh != d.charge_kwh
            ):
                bad += 1
        return bad

    def affected_offsets(self) -> list[int]:
        """Decided-hour offsets whose decision was not the policy's (guardrails, misses)."""
        return [i for i, r in enumerate(self.replay_rows) if r.reason != "policy"]

    def recovery_hours(self) -> int:
        """Worst hours from a price fault's end to the next policy decision."""
        worst = 0
        for fault in self.schedule.faults:
            if fault.kind not in API_FAULTS + DAY_AHEAD_FAULTS:
                continue
            end = fault.hour + fault.hours
            later = [
                i
                for i in range(end, len(self.replay_rows))
                if self.replay_rows[i].reason == "policy"
            ]
            worst = max(worst, (later[0] - end) if later else len(self.replay_rows) - end)
        return worst

    def metric(self, name: str, **labels: str) -> float:
        """A sample from the controller's final /metrics scrape (0 when absent)."""
        want = name + (
            "{" + ",".join(f'{k}="{v}"' for k, v in sorted(labels.items())) + "}" if labels else ""
        )
        for line in self.metrics_text.splitlines():
            if line.startswith(want + " "):
                return float(line.split()[-1])
        return 0.0

    def actions(self) -> list[str]:
        """Applied action per hour."""
        return [r.action for r in self.replay_rows]


class _ClockWatcher:
    """Follows `…/sim/clock` to know which hour the replay is in."""

    def __init__(self, broker: MosquittoBroker) -> None:
        self.hours: queue.Queue[int] = queue.Queue()
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"watch-{free_port()}")
        self.client.on_connect = lambda c, u, f, rc, p: c.subscribe(f"{PREFIX}/sim/clock", 1)
        self.client.on_message = self._on_message
        self.client.reconnect_delay_set(1, 2)
        self.client.connect_async(broker.host, broker.port)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, message: mqtt.MQTTMessage) -> None:
        if not message.payload:  # a replay clearing its retained clock as it stops
            return
        now = parse_sim_clock(bytes(message.payload)).now_utc.timestamp()
        self.hours.put(int(now - now % HOUR_S))

    def stop(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


class Stack:
    """The processes of one scenario."""

    def __init__(
        self,
        work: Path,
        prices: Path,
        model_dir: Path,
        schedule: FaultSchedule,
        hour_timeout_s: float,
        day_ahead: Path | None = None,
        metrics_port: int | None = None,
    ) -> None:
        self.work = work
        self.broker = MosquittoBroker.start_in(work / "broker", persistence=True)
        self.api_port = free_port()
        self.metrics_port = metrics_port or free_port()
        self.config = work / "controller.toml"
        self.config.write_text(
            f'site_id = "{SITE}"\nstate_dir = "{work / "controller"}"\nclock = "mqtt"\n'
            f'log_level = "WARNING"\n'
            f'[mqtt]\nhost = "{self.broker.host}"\nport = {self.broker.port}\n'
            f'[comed]\nbase_url = "http://127.0.0.1:{self.api_port}/api"\nbackoff_s = 0\n'
            f"max_attempts = 1\nread_timeout_s = 0.5\n"
            f'[policy]\nmodel_dir = "{model_dir}"\n'
            f"[metrics]\nport = {self.metrics_port}\n"
        )
        schedule.dump(work / "faults.json")
        self.replay_args = [
            "simulator",
            "replay",
            "--prices",
            str(prices),
            "--config",
            str(self.config),
            "--summary",
            str(work / "summary.json"),
            "--ledger",
            str(work / "ledger.csv"),
            "--state-dir",
            str(work / "battery"),
            "--http-port",
            str(self.api_port),
            "--faults",
            str(work / "faults.json"),
            "--hour-timeout-s",
            str(hour_timeout_s),
            "--attempt-wait-s",
            "0.5",
            "--no-progress",
            *(["--day-ahead", str(day_ahead)] if day_ahead else []),
        ]
        self.controller = self._spawn(
            ["controller", "run", "--config", str(self.config)], "controller"
        )
        self.replay = self._spawn(self.replay_args, "replay")

    def _spawn(self, args: list[str], name: str) -> subprocess.Popen[bytes]:
        log_file = (self.work / f"{name}.log").open("ab")
        return subprocess.Popen(
            [sys.executable, "-m", "controller.cli", *args],
            stdout=log_file,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def perform(self, fault: FaultSpec) -> None:
        """One process fault."""
        if fault.kind == "controller_kill":
            self.controller.kill()
            self.controller.wait()
            self.controller = self._spawn(
                ["controller", "run", "--config", str(self.config)], "controller"
            )
        elif fault.kind == "battery_kill":
            self.replay.kill()
            self.replay.wait()
            self.replay = self._spawn(self.replay_args, "replay")
        elif fault.kind == "controller_pause":
            self.controller.send_signal(signal.SIGSTOP)
            time.sleep(fault.seconds or 3.0)  # the pause itself: a real process, real time
            self.controller.send_signal(signal.SIGCONT)
        elif fault.kind == "broker_restart":
            self.broker.stop()
            time.sleep(fault.seconds or 1.0)  # the outage itself
            self.broker.start()

    def unplanned_exit(self) -> str | None:
        """Which process has exited on its own ("controller exited with 2"), or None.

        Planned exits happen inside `perform`, which restarts what it stops before it returns,
        and the replay's 0 at the end; any other exit leaves the rest waiting for hours that
        can no longer be decided, so the scenario must stop at once rather than at its deadline.
        """
        broker = self.broker.process
        processes = (
            ("controller", self.controller.poll()),
            ("replay", self.replay.poll()),
            ("broker", None if broker is None else broker.poll()),
        )
        for name, code in processes:
            if code is not None and not (name == "replay" and code == 0):
                return f"{name} exited with {code}"
        return None

    def failure_report(self, what: str) -> str:
        """`what`, with the controller's state and the end of every log: CI keeps only the
        test's output, not the scenario's directory, so the cause must travel in the error."""
        code = self.controller.poll()
        lines = [f"{what}; controller {'running' if code is None else f'exited with {code}'}"]
        for path in (self.work / "replay.log", self.work / "controller.log", self.broker.log):
            if path is None:
                continue
            text = path.read_text(errors="replace") if path.is_file() else ""
            lines += [f"--- last lines of {path} ---", *text.splitlines()[-LOG_TAIL_LINES:]]
        return "\n".join(lines)

    def scrape(self) -> str:
        """The controller's /metrics text ("" if it does not answer)."""
        try:
            return requests.get(f"http://127.0.0.1:{self.metrics_port}/metrics", timeout=5).text
        except requests.RequestException:
            return ""

    def close(self) -> int | None:
        """SIGTERM the controller (returns its exit code), stop the rest."""
        self.controller.send_signal(signal.SIGTERM)
        try:
            code: int | None = self.controller.wait(60)
        except subprocess.TimeoutExpired:
            self.controller.kill()
            code = None
        if self.replay.poll() is None:
            self.replay.kill()
        self.broker.stop()
        return code


def run_scenario(
    name: str,
    prices: Path,
    schedule: FaultSchedule,
    work: Path,
    model_dir: Path,
    hour_timeout_s: float = 30.0,
    deadline_s: float = 1800.0,
    day_ahead: Path | None = None,
    metrics_port: int | None = None,
) -> ScenarioResult:
    """Run one scenario to the end of the series and collect what both sides recorded.

    It fails at once, with the logs' tails, when any process exits unplanned; `metrics_port`
    (default: a free one) lets a test hand the controller a port it cannot listen on.
    """
    work.mkdir(parents=True, exist_ok=True)
    series = load_price_file(prices)
    started = time.monotonic()
    stack = Stack(work, prices, model_dir, schedule, hour_timeout_s, day_ahead, metrics_port)
    watcher = _ClockWatcher(stack.broker)
    done: set[int] = set()
    performed: list[str] = []
    try:
        while stack.replay.poll() != 0:
            if (exited := stack.unplanned_exit()) is not None:
                raise RuntimeError(stack.failure_report(f"scenario {name}: {exited}"))
            if time.monotonic() - started > deadline_s:
                raise TimeoutError(stack.failure_report(f"scenario {name} exceeded {deadline_s} s"))
            try:
                hour = watcher.hours.get(timeout=0.2)
            except queue.Empty:
                continue
            offset = series.index_of(hour) - HISTORY_HOURS
            for fault in schedule.process_faults_at(offset):
                if id(fault) not in done:
                    done.add(id(fault))
                    stack.perform(fault)
                    performed.append(f"{fault.kind}@{offset}")
        metrics_text = stack.scrape()
    finally:
        watcher.stop()
        code = stack.close()
    ledger = Ledger(work / "controller" / "ledger.sqlite3")
    decisions = ledger.all()
    ledger.close()
    return ScenarioResult(
        name,
        schedule,
        series,
        LedgerFile(work / "ledger.csv").rows(),
        decisions,
        json.loads((work / "summary.json").read_text()),
        metrics_text,
        time.monotonic() - started,
        code,
        performed,
    )
