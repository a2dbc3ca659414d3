"""Fault rows that attack the daemon as it runs in a house: the system clock, real processes.

Each row starts a real mosquitto, a ComEd stand-in at the real now, the wall-clock simulated
battery and `rtp-battery controller run` (see system_clock.py for the set-up they share), waits
for the current step's first decision, and then:

- `hostile_payload`: one client publishes hostile payloads on every topic the controller
  reads — huge and tiny numbers, dates far off with far offsets, bad UTF-8, 256 KB bodies,
  the battery state's meter reads (hostile_home.py) — and then asks for `charge` as the owner
  would. The controller must still hear it (the row serves the arbitrage bundle, which reads
  no meter: the parser still validates the reads and must refuse them all).
- `dribbling_feed`: ComEd answers valid headers and then a byte every two seconds. While the
  daemon's first tick waits on it the owner asks for `charge`: the tick deadline must free the
  daemon for it within seconds, and the step's decision must be stamped when it was taken.
- `mode_burst`: 200 mode changes in about a second, the last one `discharge`; the last must
  end in force — the revision shown on the retained `…/controller/mode`, the battery's
  applied command and the ledger's last owner's decision.

Waits are for real events (a message, a request), each with a deadline.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion

from controller.core.profiles import get_profile
from controller.core.timestamps import format_iso_utc, parse_iso_utc
from controller.model.bundle import read_manifest
from simulator.faults.hostile_home import hostile_home_intervals
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.faults.system_clock import (
    PREFIX,
    Holdable,
    Watcher,
    spawn,
    stand_in,
    stop_process,
    write_config,
)
from simulator.world.comed_api import ComedApiServer, Fault

__all__ = [
    "ATTACK_HEADER",
    "ATTACK_ROWS",
    "BURST",
    "TICK_DEADLINE_S",
    "AttackResult",
    "run_attack_row",
]

ATTACKS = ("hostile_payload", "dribbling_feed", "mode_burst")
BURST = 200
TICK_DEADLINE_S = 4.0
"""`comed.tick_deadline_s` in these rows: a dribbling tick ends this long after it began."""
FAR = "9999-12-31T23:59:59-14:00"
MODE_SET = f"{PREFIX}/controller/mode/set"


def hostile_payloads() -> dict[str, list[bytes]]:
    """Per topic the controller subscribes to, the payloads that once killed paho's thread and
    their neighbours (JSON's own edge cases, sizes, encodings)."""
    state = {
        "schema": 1,
        "charge_kwh": 5.0,
        "capacity_kwh": 13.5,
        "max_energy_per_hour_kwh": 5.0,
        "mode": "idle",
        "as_of_utc": "2026-01-01T00:00:00Z",
    }
    odd_values: list[object] = [1e308, -1e308, 5e-324, 10**400, -0.0, "NaN", None, [], {}]
    states = [json.dumps(state | {"as_of_utc": FAR}).encode()]
    states += [json.dumps(state | {"as_of_utc": "0001-01-01T00:00:00+14:00"}).encode()]
    states += [json.dumps(state | {"charge_kwh": value}).encode() for value in odd_values]
    states += [json.dumps(state | {"capacity_kwh": 1e-320}).encode()]
    homes = hostile_home_intervals(parse_iso_utc(str(state["as_of_utc"])))
    states += [json.dumps(state | {"home_intervals": reads}).encode() for reads in homes]
    modes = [
        b'{"mode":"charge","for_minutes":1e300}',
        b'{"mode":"idle","for_minutes":1e12}',
        b'{"mode":"charge","for_minutes":1e-300}',
        f'{{"mode":"charge","until_utc":"{FAR}"}}'.encode(),
        b'{"mode":"charge","until_utc":"0001-01-01T00:00:00+14:00"}',
        b'{"mode":"charge","until_utc":"2026-13-45T99:99:99Z"}',
        b'{"mode":"charge","for_minutes":1e400}',
        b'{"mode":"\xff\xfe"}',
        b"\xff\xfe\xfd charge",
        b"[" * 10_000 + b"]" * 10_000,
    ]
    common = [b"\xc3\x28\xa0\xa1", b"x" * 256 * 1024, b'{"a":"' + b"y" * 256 * 1024 + b'"}', b"\0"]
    return {
        f"{PREFIX}/battery/state": states + common,
        MODE_SET: modes + common,
        f"{PREFIX}/sim/clock": [f'{{"schema":1,"now_utc":"{FAR}"}}'.encode(), *common],
        "homeassistant/status": [b"online" * 50_000, *common],
    }


class Dribbling:
    """A ComEd fault hook: while `on`, every answer is the true one, a byte every 2 s."""

    def __init__(self) -> None:
        self.on = threading.Event()
        self.requests = 0
        self.first_request_utc: float | None = None

    def __call__(self, params: dict[str, str]) -> Fault | None:
        """The dribble while on, else no fault."""
        if not self.on.is_set():
            return None
        self.requests += 1
        if self.first_request_utc is None:
            self.first_request_utc = time.time()
        return Fault(dribble_s=2.0, real_body=True)


@dataclass
class AttackResult:
    """What one row saw: decisions, applied ids, modes, and the times that matter."""

    name: str
    step_start_utc: int
    decisions: list[dict[str, Any]]
    applied: list[str]
    modes: list[dict[str, Any]]
    controller_exit: int | None
    owner_delay_s: float | None = None
    """Seconds from the owner's request to the battery applying it (None: never)."""
    decided_after_fetch_s: float | None = None
    """dribbling_feed: the step's `decided_at_utc` minus the first dribbled request's arrival
    (about the tick deadline when stamped as taken; negative when stamped at the tick's start)."""
    ledger_steps: list[int] = field(default_factory=list)
    """The steps the ledger holds a policy's (or guardrail's) decision for."""
    last_owner_action: str | None = None
    """The ledger's last owner's decision's action (mode_burst)."""
    problems: list[str] = field(default_factory=list)

    def step_decisions(self) -> list[dict[str, Any]]:
        """The policy's (or a guardrail's) distinct decisions for the row's step."""
        step = format_iso_utc(self.step_start_utc)
        by_id = {
            d["decision_id"]: d
            for d in self.decisions
            if d["hour_start_utc"] == step and d["reason"] != "owner_override"
        }
        return list(by_id.values())

    def duplicates(self) -> int:
        """More than one decision of the policy's for the step."""
        return max(0, len(self.step_decisions()) - 1)

    def lost(self) -> int:
        """The step not decided at all (the ledger's word: under a forced mode the published
        record is the owner's, the policy's decision is in the ledger only)."""
        return 0 if self.step_start_utc in self.ledger_steps else 1

    def row(self, model: str) -> str:
        """One Markdown row for the attack table (`ATTACK_HEADER`)."""
        owner = "—" if self.owner_delay_s is None else f"{self.owner_delay_s:.1f}"
        last = "—"
        if self.name == "mode_burst" and self.modes:
            shown = self.modes[-1]
            last = f"{shown.get('mode')} r{shown.get('revision')} / ledger {self.last_owner_action}"
        stamped = "—" if self.decided_after_fetch_s is None else f"{self.decided_after_fetch_s:.1f}"
        problems = "; ".join(self.problems) or "none"
        return (
            f"| {self.name} | {model} | {1 - self.lost()}/1 | {self.duplicates()} | "
            f"{self.lost()} | {owner} | {stamped} | {last} | {self.controller_exit} | {problems} |"
        )


ATTACK_HEADER = (
    "| attack (system clock) | model | step decided | duplicates | lost | owner's charge applied "
    "after (s) | decided after the first dribbled request (s) | last mode shown / in the ledger "
    "| controller exit | problems |\n|---|---|---|---|---|---|---|---|---|---|"
)
ATTACK_ROWS = (
    ("hostile_payload", "default"),
    ("dribbling_feed", "da-hourly"),
    ("mode_burst", "da-hourly"),
    ("mode_burst", "default"),
)
"""(row, bundle under models/) as the benchmark runs them."""


def _publisher(broker: MosquittoBroker) -> mqtt.Client:
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"attacker-{time.monotonic_ns()}")
    client.max_inflight_messages_set(1000)
    client.connect(broker.host, broker.port)
    client.loop_start()
    return client


def _owner_applied(watcher: Watcher, after: int) -> list[dict[str, Any]]:
    """The owner's decisions the battery applied, beyond the first `after` decision records."""
    return [
        d
        for d in watcher.decisions[after:]
        if d["reason"] == "owner_override" and d["decision_id"] in watcher.applied
    ]


def _request_charge(broker: MosquittoBroker, watcher: Watcher, result: AttackResult) -> None:
    """Ask for `charge` as Home Assistant would, and time it until the battery applied it."""
    with watcher.lock:
        seen = len(watcher.decisions)
    sent = time.monotonic()
    client = _publisher(broker)
    client.publish(MODE_SET, "charge", qos=1).wait_for_publish(10)
    client.disconnect()
    client.loop_stop()
    watcher.wait(
        lambda w: any(d["action"] == "charge" for d in _owner_applied(w, seen)),
        60,
        "the owner's charge applied",
    )
    result.owner_delay_s = time.monotonic() - sent


def _hostile(broker: MosquittoBroker, watcher: Watcher, result: AttackResult) -> None:
    client = _publisher(broker)
    for topic, payloads in hostile_payloads().items():
        for payload in payloads:
            client.publish(topic, payload, qos=1, retain=False).wait_for_publish(10)
    client.disconnect()
    client.loop_stop()
    _request_charge(broker, watcher, result)


def _burst(broker: MosquittoBroker, watcher: Watcher, result: AttackResult, work: Path) -> None:
    names = ["charge", "idle", "discharge", "auto"]
    requests = [names[i % 4] for i in range(BURST - 1)] + ["discharge"]
    client = _publisher(broker)
    infos = [client.publish(MODE_SET, name, qos=1) for name in requests]
    for info in infos:
        info.wait_for_publish(10)
    client.disconnect()
    client.loop_stop()
    watcher.wait(
        lambda w: bool(w.modes) and w.modes[-1].get("revision") == BURST,
        60,
        f"revision {BURST} shown on the retained mode",
    )
    watcher.wait(
        lambda w: any(f":owner:{BURST}-" in d for d in w.applied[-1:]),
        60,
        f"the battery applying revision {BURST}",
    )
    ledger = sqlite3.connect(work / "state" / "ledger.sqlite3")
    try:
        (action,) = ledger.execute(
            "SELECT action FROM owner_decisions ORDER BY rowid DESC LIMIT 1"
        ).fetchone()
    finally:
        ledger.close()
    result.last_owner_action = str(action)


def _dribble_start(
    broker: MosquittoBroker, watcher: Watcher, result: AttackResult, hook: Dribbling
) -> None:
    deadline = time.monotonic() + 60
    while hook.requests == 0:  # the first tick is waiting on the dribble
        if time.monotonic() > deadline:
            raise TimeoutError("the controller never asked ComEd")
        time.sleep(0.05)
    _request_charge(broker, watcher, result)
    hook.on.clear()


def run_attack_row(name: str, work: Path, model_dir: Path) -> AttackResult:
    """Run one row (see the module docstring) against a daemon serving `model_dir`."""
    if name not in ATTACKS:
        raise ValueError(f"unknown attack row {name!r}; choose one of {ATTACKS}")
    work.mkdir(parents=True, exist_ok=True)
    dribble = Dribbling()
    if name == "dribbling_feed":
        dribble.on.set()
    api = stand_in(time.time(), Holdable())
    api.fault = dribble
    broker = MosquittoBroker.start_in(work / "broker", persistence=False)
    watcher = Watcher(broker)
    config = _config(work, broker, api, model_dir)
    if name == "dribbling_feed":  # its first, dribbled tick is past the decide-by: it decides
        config.write_text(
            config.read_text() + "[schedule]\nfirst_attempt_minute = 0\ndecide_by_minute = 0\n"
        )
    step_s = get_profile(read_manifest(model_dir).profile).cadence.step_s
    battery_args = ["simulator", "battery", "--config", str(config)]
    battery_args += ["--state-dir", str(work / "battery"), "--metrics-port", "0"]
    battery = spawn(battery_args, work / "battery.log")
    controller = None
    moment = int(time.time())
    result = AttackResult(name, moment - moment % step_s, [], [], [], None)
    try:
        watcher.wait(lambda w: w.states > 0, 30, "the battery's first retained state")
        controller = spawn(["controller", "run", "--config", str(config)], work / "controller.log")
        _attack(name, broker, watcher, result, work, dribble, step_s)
        if controller.poll() is not None:
            result.problems.append(f"controller exited {controller.returncode}")
    except TimeoutError as error:
        result.problems.append(str(error))
    finally:
        result.controller_exit = stop_process(controller)
        stop_process(battery)
        with watcher.lock:
            result.decisions = list(watcher.decisions)
            result.applied = list(watcher.applied)
            result.modes = list(watcher.modes)
        result.ledger_steps = [step for step, _ in _ledger_decisions(work)]
        watcher.stop()
        broker.stop()
        api.stop()
    return result


def _config(work: Path, broker: MosquittoBroker, api: ComedApiServer, model_dir: Path) -> Path:
    """system_clock's config, a short tick deadline, and Home Assistant discovery (so the
    controller reads the birth topic too)."""
    config = write_config(work, broker, api, model_dir)
    deadline = f"[comed]\ntick_deadline_s = {TICK_DEADLINE_S}\n"
    text = config.read_text().replace("[comed]\n", deadline)
    config.write_text(text + "[homeassistant]\ndiscovery = true\n")
    return config


def _attack(
    name: str,
    broker: MosquittoBroker,
    watcher: Watcher,
    result: AttackResult,
    work: Path,
    dribble: Dribbling,
    step_s: int,
) -> None:
    """The row's attack, once the daemon runs; the step it judges is the first one decided."""
    if name == "dribbling_feed":  # the attack is the start itself
        _dribble_start(broker, watcher, result, dribble)
        step, decided_at_utc = _ledger_first_decision(work, result.step_start_utc, step_s)
        result.step_start_utc = step
        assert dribble.first_request_utc is not None
        result.decided_after_fetch_s = decided_at_utc - dribble.first_request_utc
        return
    watcher.wait(_decided(result.step_start_utc, step_s), 90, "the step's decision")
    result.step_start_utc = _first_step(watcher)
    if name == "hostile_payload":
        _hostile(broker, watcher, result)
    else:
        _burst(broker, watcher, result, work)


def _decided(step_start_utc: int, step_s: int) -> Callable[[Watcher], bool]:
    """A policy (or guardrail) decision for the step the daemon started in, or the next one
    (a 5-minute slot can end during start-up)."""
    steps = {format_iso_utc(step_start_utc), format_iso_utc(step_start_utc + step_s)}
    return lambda w: any(
        d["hour_start_utc"] in steps and d["reason"] != "owner_override" for d in w.decisions
    )


def _first_step(watcher: Watcher) -> int:
    """The step of the first policy (or guardrail) decision seen."""
    with watcher.lock:
        first = next(d for d in watcher.decisions if d["reason"] != "owner_override")
    return parse_iso_utc(first["hour_start_utc"])


def _ledger_decisions(work: Path) -> list[tuple[int, float]]:
    """The ledger's policy (or guardrail) decisions: (step start, decided_at_utc)."""
    path = work / "state" / "ledger.sqlite3"
    if not path.exists():
        return []
    ledger = sqlite3.connect(path)
    try:
        rows = ledger.execute("SELECT slot_start_utc, decided_at_utc FROM decisions").fetchall()
    finally:
        ledger.close()
    return [(int(step), float(at)) for step, at in rows]


def _ledger_first_decision(work: Path, step_start_utc: int, step_s: int) -> tuple[int, float]:
    """The first of the two steps (see `_decided`) the ledger decides, once it does."""
    deadline = time.monotonic() + 180
    while time.monotonic() < deadline:
        decided = dict(_ledger_decisions(work))
        for step in (step_start_utc, step_start_utc + step_s):
            if step in decided:
                return step, decided[step]
        time.sleep(0.2)
    raise TimeoutError("timed out after 180 s waiting for the step's decision in the ledger")
