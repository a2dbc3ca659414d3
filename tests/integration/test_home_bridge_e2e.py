"""Behind the meter on the system clock, every piece real: `rtp-battery controller run`
serving `models/da5-home` (export "none": the bridge's `mode` strategy cannot export) and
`rtp-battery bridge powerwall` as processes, a real mosquitto, the real pypowerwall against
the HTTPS gateway stand-in, ComEd's stand-in at the real now, all on 127.0.0.1.

Why this and not only the lockstep replay (test_home_replay_e2e.py): there the simulated
Powerwall reports the reads; here they come from the bridge's own integration of the
gateway's `/api/meters/aggregates`, and the daemon's command goes back out through the bridge
as an operation write on the gateway.

A 5-minute read needs 80 % of its 5 minutes sampled (meter_reads.py), and a decision needs
the last hour of reads (`stale_home_load`), so on the real clock the bridge's first read is
4 to 9 minutes away and its hour an hour away. The short tests therefore check the two ends:
a daemon with no reads idles with `stale_home_load` (and the bridge holds the gateway at its
charge), and a daemon restarted with the last hour in its store (what it stored while it ran
before) decides by its policy and the gateway carries it out; hostile `home_intervals` sent to
that running daemon are refused, stored nowhere, and control goes on. The long test
(`HOME_BRIDGE_LONG_E2E=1`, 5–10 minutes) waits for the bridge's first read itself: it lands in
the daemon's store at the gateway's power, and the slot it ends is decided on it.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sqlite3
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from controller.core.timestamps import format_iso_utc
from controller.stores.home_energy import HomeEnergyStore
from controller.wire.messages import PayloadError, parse_state
from simulator.faults.hostile_home import hostile_home_intervals
from simulator.faults.system_clock import Holdable, spawn, stand_in, stop_process
from simulator.shared_data import REPO_ROOT
from simulator.world.embedded_broker import free_port
from simulator.world.powerwall_gateway import GatewayStandIn, GatewayState
from tests.conftest import Broker, Subscriber, metric_lines, wait_until

pytestmark = pytest.mark.skipif(
    shutil.which("mosquitto") is None,
    reason="mosquitto not installed: apt-get install mosquitto (.ci/run does)",
)
SITE = "pwhome"
PREFIX = f"rtp-battery/{SITE}"
HOME_MODEL = REPO_ROOT / "models" / "da5-home"
STEP_S = 300
LOAD_W, SOLAR_W = 1200.0, 600.0
"""What the gateway stand-in reports: a 5-minute read is 0.1 kWh of load and 0.05 kWh of PV."""
READ_KWH = (LOAD_W * STEP_S / 3.6e6, SOLAR_W * STEP_S / 3.6e6)
SOE_PERCENT = 50.0
OWNER_MODE, OWNER_RESERVE_PERCENT = "self_consumption", 20.0
OWNER: dict[str, object] = {"backup_reserve_percent": 20.0, "real_mode": OWNER_MODE}
BRIDGE_RESERVE_PERCENT = 30
HOUR_STEPS = 12
STARTUP_MARGIN_S = 40
"""A restarted daemon's first decision must fall in the slot its stored hour ends at."""


@dataclass
class Home:
    """The running stack, and where to look."""

    gateway: GatewayState
    subscriber: Subscriber
    state_dir: Path
    daemon: subprocess.Popen[bytes]
    daemon_metrics_port: int
    work: Path

    def log(self) -> str:
        """The daemon's and the bridge's output, for an assertion's message."""
        daemon = (self.work / "controller.log").read_text(errors="replace")[-3000:]
        bridge = (self.work / "bridge.log").read_text(errors="replace")[-1500:]
        return f"--- controller\n{daemon}\n--- bridge\n{bridge}"

    def decision(self, step_start_utc: int) -> dict[str, object] | None:
        """The ledger's decision for the step (None: not decided yet)."""
        path = self.state_dir / "ledger.sqlite3"
        if not path.exists():
            return None
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            db.row_factory = sqlite3.Row
            row = db.execute(
                "SELECT decision_id, action, reason, detail FROM decisions "
                "WHERE slot_start_utc = ?",
                (step_start_utc,),
            ).fetchone()
        return None if row is None else dict(row)

    def first_decision(
        self, steps: tuple[int, ...], timeout_s: float
    ) -> tuple[int, dict[str, object]]:
        """The first of `steps` the ledger decides, once it does."""
        found: list[tuple[int, dict[str, object]]] = []

        def decided() -> bool:
            found[:] = [(s, d) for s in steps if (d := self.decision(s)) is not None][:1]
            return bool(found)

        wait_until(decided, timeout_s, f"a decision for one of {list(map(format_iso_utc, steps))}")
        return found[0]

    def stored(self) -> dict[int, tuple[float, float]]:
        """The daemon's home energy store: interval end → (load kWh, PV kWh)."""
        path = self.state_dir / "home_energy.sqlite3"
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            rows = db.execute("SELECT interval_end_utc, load_kwh, pv_kwh FROM home_intervals")
            return {int(end): (float(load), float(pv)) for end, load, pv in rows}

    def bridge_state(self) -> dict[str, object] | None:
        """The bridge's last battery state."""
        raw = self.subscriber.last(f"{PREFIX}/battery/state")
        return None if raw is None else dict(json.loads(raw))

    def applied(self, decision_id: object) -> bool:
        """The bridge reports the decision applied."""
        state = self.bridge_state()
        return state is not None and state.get("applied_decision_id") == decision_id

    def rejected_states(self) -> float | None:
        """The daemon's count of refused battery states (None while /metrics is not up)."""
        try:
            lines = metric_lines(
                self.daemon_metrics_port, "rtp_battery_battery_state_rejected_total "
            )
        except OSError:
            return None
        return float(lines[0].split()[-1]) if lines else 0.0


def _config(
    work: Path, broker: Broker, comed_url: str, gateway_host: str, metrics_port: int
) -> Path:
    """One TOML for both processes, as an owner runs them."""
    path = work / "home.toml"
    path.write_text(
        f'site_id = "{SITE}"\nstate_dir = "{work / "state"}"\nclock = "system"\n'
        'log_level = "INFO"\n'
        f'[mqtt]\nhost = "{broker.host}"\nport = {broker.port}\n'
        f'[comed]\nbase_url = "{comed_url}"\nbackoff_s = 0\nmax_attempts = 1\n'
        "read_timeout_s = 5\n"
        f'[policy]\nmodel_dir = "{HOME_MODEL}"\n'
        f"[metrics]\nport = {metrics_port}\n"
        f'[battery]\nexport = "none"\nreserve_percent = {BRIDGE_RESERVE_PERCENT}\n'
        "[schedule]\nslot_decide_by_s = 30\n"  # a guardrail idle is final 30 s into its step
        f'[powerwall]\nhost = "{gateway_host}"\npassword = "customer-pw"\npoll_s = 1\n'
        "metrics_port = 0\n"
    )
    return path


def _seed_last_hour(state_dir: Path, end_utc: int) -> dict[int, tuple[float, float]]:
    """The hour of reads a daemon that ran behind this bridge until `end_utc` had stored."""
    reads = {end_utc - k * STEP_S: READ_KWH for k in range(HOUR_STEPS)}
    state_dir.mkdir(parents=True, exist_ok=True)
    store = HomeEnergyStore(state_dir / "home_energy.sqlite3")
    try:
        store.add([(end, *read) for end, read in sorted(reads.items())], float(end_utc))
    finally:
        store.close()
    return reads


@contextmanager
def _home(
    tmp_path: Path, broker: Broker, subscriber: Subscriber, seed_hour: bool
) -> Iterator[tuple[Home, int]]:
    """The stack running; with `seed_hour` the store holds the hour to the current slot's
    start (second of the pair)."""
    state = GatewayState(
        soe_percent=SOE_PERCENT, mode=OWNER_MODE, reserve_percent=OWNER_RESERVE_PERCENT,
        load_w=LOAD_W, solar_w=SOLAR_W,
    )  # fmt: skip
    api = stand_in(time.time(), Holdable())
    try:
        with GatewayStandIn(state) as gateway:
            metrics_port = free_port()
            config = _config(tmp_path, broker, api.base_url, gateway.host, metrics_port)
            state_dir = tmp_path / "state"
            now = time.time()
            slot = int(now) - int(now) % STEP_S
            if seed_hour:
                _seed_last_hour(state_dir, slot)
            bridge = spawn(
                ["bridge", "powerwall", "--config", str(config)], tmp_path / "bridge.log"
            )
            daemon: subprocess.Popen[bytes] | None = None
            try:
                wait_until(
                    lambda: subscriber.last(f"{PREFIX}/battery/state"), 30, "the bridge's state"
                )
                run = ["controller", "run", "--config", str(config)]
                daemon = spawn(run, tmp_path / "controller.log")
                home = Home(state, subscriber, state_dir, daemon, metrics_port, tmp_path)
                yield home, slot
                assert daemon.poll() is None, home.log()
            finally:
                daemon_exit = stop_process(daemon)
                bridge_exit = stop_process(bridge)
            assert (daemon_exit, bridge_exit) == (0, 0), home.log()
            assert state.operations()[-1] == OWNER  # the owner's setting back on SIGTERM
    finally:
        api.stop()


def _expected_operation(action: object) -> dict[str, object]:
    """The bridge's `mode` strategy: what it writes on the gateway for the action (charge:
    backup; discharge: self-powered down to the bridge's reserve; idle: the reserve raised to
    the charge, which holds it)."""
    if action == "charge":
        return {"backup_reserve_percent": OWNER_RESERVE_PERCENT, "real_mode": "backup"}
    reserve = BRIDGE_RESERVE_PERCENT if action == "discharge" else math.ceil(SOE_PERCENT)
    return {"backup_reserve_percent": reserve, "real_mode": "self_consumption"}


def test_a_daemon_without_the_hour_of_reads_idles_and_the_bridge_holds_the_charge(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    with _home(tmp_path, mosquitto, subscriber, seed_hour=False) as (home, slot):
        _, decision = home.first_decision((slot, slot + STEP_S), 75)
        assert decision["reason"] == "stale_home_load", home.log()
        assert decision["action"] == "idle"
        assert (
            decision["detail"]
            == f"the home's metered load of 0 of the last {HOUR_STEPS} steps is known"
        )
        wait_until(lambda: home.applied(decision["decision_id"]), 30, "the bridge applying it")
        assert home.gateway.operations()[-1] == _expected_operation("idle")
        assert home.stored() == {}  # the bridge has no 5-minute read yet: nothing made up
        assert home.bridge_state()["home_intervals"] == []  # type: ignore[index]


def test_a_daemon_with_the_hour_decides_by_policy_and_refuses_hostile_reads(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    # the one wait on the clock: a stored hour ends at a mark already passed, so the daemon's
    # first decision must come before the next one
    if STEP_S - time.time() % STEP_S < STARTUP_MARGIN_S:
        wait_until(
            lambda: time.time() % STEP_S < STEP_S - STARTUP_MARGIN_S,
            STARTUP_MARGIN_S + 5,
            "the next slot",
        )
    with _home(tmp_path, mosquitto, subscriber, seed_hour=True) as (home, slot):
        seeded = home.stored()
        step, decision = home.first_decision((slot, slot + STEP_S), 60)
        assert (step, decision["reason"]) == (slot, "policy"), home.log()
        wait_until(lambda: home.applied(decision["decision_id"]), 30, "the bridge applying it")
        assert home.gateway.operations()[-1] == _expected_operation(decision["action"])
        assert home.stored() == seeded

        hostile = _hostile_states()
        wait_until(lambda: home.rejected_states() is not None, 30, "the daemon's /metrics")
        rejected = home.rejected_states()
        assert rejected is not None
        for payload in hostile:
            subscriber.publish(f"{PREFIX}/battery/state", payload, retain=False)
        wait_until(
            lambda: (home.rejected_states() or 0) >= rejected + len(hostile), 30, "the refusals"
        )
        assert home.rejected_states() == rejected + len(hostile)  # each one, and nothing else
        assert "home_intervals" in home.log()  # refused for its reads (logged once per kind)
        assert home.stored() == seeded | _bridge_reads(home)  # nothing of them stored

        # control goes on: the owner's charge goes out through the bridge to the gateway
        writes = len(home.gateway.operations())
        subscriber.publish(f"{PREFIX}/controller/mode/set", "charge", retain=False)
        wait_until(lambda: len(home.gateway.operations()) > writes, 30, "the owner's charge")
        assert home.gateway.operations()[-1] == _expected_operation("charge")
        assert home.daemon.poll() is None, home.log()
        assert "Traceback" not in home.log()


def _hostile_states() -> list[bytes]:
    """The bridge's own state, stamped a second ahead of it (so no age check refuses it
    first), with each hostile `home_intervals`."""
    as_of_utc = int(time.time()) + 2
    state = {
        "schema": 1, "charge_kwh": 6.75, "capacity_kwh": 13.5, "max_energy_per_hour_kwh": 5.0,
        "mode": "idle", "as_of_utc": format_iso_utc(as_of_utc),
    }  # fmt: skip
    return [
        json.dumps(state | {"home_intervals": reads}).encode()
        for reads in hostile_home_intervals(as_of_utc)
    ]


def _bridge_reads(home: Home) -> dict[int, tuple[float, float]]:
    """Every read the bridge has published so far."""
    reads: dict[int, tuple[float, float]] = {}
    with home.subscriber.lock:
        payloads = list(home.subscriber.messages.get(f"{PREFIX}/battery/state", []))
    for payload in payloads:
        try:
            state = parse_state(payload)
        except PayloadError:
            continue  # the test's own hostile ones
        for read in state.home_intervals:
            reads[int(read.interval_end_utc.timestamp())] = (read.load_kwh, read.pv_kwh)
    return reads


@pytest.mark.slow
@pytest.mark.skipif(
    not os.environ.get("HOME_BRIDGE_LONG_E2E"),
    reason="5-10 minutes on the real clock (the bridge's first 5-minute read): "
    "HOME_BRIDGE_LONG_E2E=1 runs it",
)
def test_the_bridges_first_read_lands_in_the_store_and_its_slot_decides_on_it(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    with _home(tmp_path, mosquitto, subscriber, seed_hour=True) as (home, slot):
        seeded = home.stored()
        wait_until(lambda: set(home.stored()) - set(seeded), 11 * 60, "the bridge's first read")
        first = min(set(home.stored()) - set(seeded))
        # the first mark whose interval the bridge sampled for 80 % of its 5 minutes
        assert first in (slot + STEP_S, slot + 2 * STEP_S), home.log()
        read = home.stored()[first]
        assert read == pytest.approx(READ_KWH, abs=1e-6)
        assert _bridge_reads(home)[first] == read  # as the bridge published it
        _, decision = home.first_decision((first,), 90)
        if first == slot + STEP_S:  # contiguous with the stored hour: 11 stored + the bridge's
            assert decision["reason"] == "policy", home.log()
        else:  # the bridge started too late in its first interval: a gap before its read
            assert decision["reason"] == "stale_home_load", home.log()
            assert decision["detail"] == (
                f"the home's metered load of 1 of the last {HOUR_STEPS} steps is known"
            )
        wait_until(lambda: home.applied(decision["decision_id"]), 30, "the bridge applying it")
        assert home.gateway.operations()[-1] == _expected_operation(decision["action"])
        load_kw = metric_lines(home.daemon_metrics_port, "rtp_battery_home_load_kw ")
        assert float(load_kw[0].split()[-1]) == pytest.approx(LOAD_W / 1000)
