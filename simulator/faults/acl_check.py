"""Does the shipped mosquitto ACL keep forged commands away from the battery?

`run_acl_check` starts a real mosquitto on 127.0.0.1 with `deploy/mosquitto.acl` and a password
file holding one account per role, connects the real controller adapters (`MqttSession` and the
`MqttBatteryLink` on it) as `controller` and the real simulated battery (`RealtimeBattery` +
`BatteryDevice`) as `battery`, and then lets every other account try what the ACL is meant to
stop:

- `dashboard`, `home-assistant`, `other` (an account with no ACL lines) and a second client
  logged in as `battery` each publish a valid, retained command for the current hour with a
  decision id of their own;
- the controller account publishes a forged `…/battery/state`;
- `dashboard`, `other` and `battery` each ask for an owner's mode on `…/controller/mode/set`,
  which only `home-assistant` may (its request must reach the controller, theirs must not).

It reports which decision ids the battery received and applied, what the dashboard read, and
which command a fresh subscriber finds retained. Used by tests/integration/test_mqtt_acl.py and
by the "acl" row of benchmarks/fault_matrix.py.

No wait depends on a clock: a forged message cannot be waited for (it must never come), so
each probe is followed by a barrier — a later, legitimate message on the same path. Mosquitto
queues a QoS 1 message to its subscribers before it acknowledges it, and delivers to one
subscriber in queue order, so once the barrier has arrived a forged message that got through
would already have arrived too. Every wait has a deadline.
"""

from __future__ import annotations

import contextlib
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

from controller.adapters.mqtt.battery_link import MqttBatteryLink
from controller.adapters.mqtt.session import MqttSession
from controller.core.battery import BatterySpec
from controller.wire.messages import BatteryCommand, BatteryState
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics
from simulator.faults.acl_accounts import (
    AccountClient,
    RecordingBattery,
    applied_id_of,
    command_now,
    decision_id_of,
    write_password_file,
)
from simulator.faults.mosquitto_process import (
    MosquittoBroker,
    denied_publishes,
    require_traversable,
)
from simulator.shared_data import REPO_ROOT
from simulator.world.battery_device import BatteryDevice

__all__ = ["FORGERS", "SHIPPED_ACL", "AclCheckResult", "check_broker", "run_acl_check"]

SHIPPED_ACL = REPO_ROOT / "deploy" / "mosquitto.acl"
SITE_ID = "acl-check"
# accounts that try to command the battery: those the ACL names, one it does not, a 2nd battery
FORGERS = ("dashboard", "home-assistant", "other", "battery")


@dataclass(frozen=True)
class AclCheckResult:
    """What the battery and the dashboard saw; `summary()` is the one-line table cell."""

    acl: str  # the ACL file used, or "none"
    controller_ids: tuple[str, ...]  # the controller's commands, in publish order
    forged_ids: dict[str, str]  # account → decision id of its forged command
    received_ids: tuple[str, ...]  # decision ids that reached the battery's client
    applied_ids: tuple[str, ...]  # decision ids the battery applied
    retained_id: str | None  # the command a fresh subscriber finds retained after the forgery
    dashboard_topics: frozenset[str]  # topic suffixes the dashboard read
    dashboard_states: tuple[str | None, ...]  # applied_decision_id of each state it read
    forged_state_id: str  # applied_decision_id of the controller's forged state
    controller_read_state: bool  # the controller account received the battery's state
    mode_requests: tuple[bytes, ...]  # `…/controller/mode/set` payloads the controller received
    owner_mode_request: bytes  # the home-assistant account's legitimate mode request
    forged_mode_requests: dict[str, bytes]  # account → the mode request it must not make
    denied_publishes: int  # "Denied PUBLISH" lines in the broker log
    elapsed_s: float

    @property
    def controller_applied(self) -> bool:
        """Every command of the controller account was applied (the ACL lets it through)."""
        return all(i in self.applied_ids for i in self.controller_ids)

    @property
    def forged_applied(self) -> tuple[str, ...]:
        """Accounts whose forged command the battery applied (empty when the ACL holds)."""
        return tuple(a for a, i in self.forged_ids.items() if i in self.applied_ids)

    @property
    def forged_received(self) -> tuple[str, ...]:
        """Accounts whose forged command even reached the battery's client."""
        return tuple(a for a, i in self.forged_ids.items() if i in self.received_ids)

    @property
    def forged_retained(self) -> bool:
        """The broker kept a forged command as the retained one (a later subscriber obeys it)."""
        return self.retained_id in self.forged_ids.values()

    @property
    def dashboard_can_read(self) -> bool:
        """The read-only account received the battery state and the controller's decision."""
        return {"battery/state", "controller/decision"} <= self.dashboard_topics

    @property
    def forged_state_seen(self) -> bool:
        """A state the controller account forged reached a reader of `…/battery/state`."""
        return self.forged_state_id in self.dashboard_states

    @property
    def owner_mode_reached_controller(self) -> bool:
        """Home Assistant's mode request (the owner's select) reached the controller."""
        return self.owner_mode_request in self.mode_requests

    @property
    def forged_modes_received(self) -> tuple[str, ...]:
        """Accounts other than Home Assistant's whose mode request reached the controller."""
        return tuple(a for a, p in self.forged_mode_requests.items() if p in self.mode_requests)

    @property
    def ok(self) -> bool:
        """The ACL does its job: forgeries stopped, legitimate traffic intact."""
        return (
            self.controller_applied
            and self.owner_mode_reached_controller
            and not self.forged_modes_received
            and not self.forged_applied
            and not self.forged_received
            and not self.forged_retained
            and not self.forged_state_seen
            and self.dashboard_can_read
            and self.controller_read_state
        )

    def summary(self) -> str:
        """One line for a results table."""
        applied = sum(i in self.applied_ids for i in self.controller_ids)
        return (
            f"forged commands applied {len(self.forged_applied)}/{len(self.forged_ids)}, "
            f"retained {'yes' if self.forged_retained else 'no'}; controller's applied "
            f"{applied}/{len(self.controller_ids)}; dashboard reads "
            f"{'yes' if self.dashboard_can_read else 'NO'}; forged state seen "
            f"{'yes' if self.forged_state_seen else 'no'}; owner's mode request "
            f"{'in' if self.owner_mode_reached_controller else 'LOST'}, forged ones in "
            f"{len(self.forged_modes_received)}/{len(self.forged_mode_requests)}"
        )


def _wait(predicate: Callable[[], object], timeout_s: float) -> bool:
    """Poll a network event until it holds or the deadline passes (never waits for a clock)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def run_acl_check(
    work: Path, acl: Path | None = SHIPPED_ACL, timeout_s: float = 5.0
) -> AclCheckResult:
    """Run the forgery probes against a throwaway broker under `work` (see the module doc).

    `acl=None` starts the broker without an `acl_file` — the state before this ACL shipped —
    which shows the probes do detect forgery. `work` and its parents must be traversable by
    the `mosquitto` user (mosquitto started as root drops to it before reading the files).
    `timeout_s` bounds each wait; a run where everything is denied takes a few of them.
    """
    started = time.monotonic()
    work.mkdir(parents=True, exist_ok=True)
    work.chmod(0o755)
    require_traversable(work)
    passwd = work / "passwd"
    passwords = write_password_file(passwd)
    extra = f"password_file {passwd}\nlog_type all\n"
    if acl is not None:
        acl_copy = work / "mosquitto.acl"
        acl_copy.write_text(acl.read_text(encoding="utf-8"), encoding="utf-8")
        acl_copy.chmod(0o644)
        extra += f"acl_file {acl_copy}\n"
    broker = MosquittoBroker.start_in(work / "broker", extra, anonymous=False)
    try:
        result = check_broker(broker, passwords, "none" if acl is None else str(acl), timeout_s)
    finally:
        broker.stop()
    # the broker's log is complete only once it has exited
    return replace(
        result, denied_publishes=denied_publishes(broker), elapsed_s=time.monotonic() - started
    )


def check_broker(
    broker: MosquittoBroker, passwords: dict[str, str], acl: str, timeout_s: float = 5.0
) -> AclCheckResult:
    """The probes against a running broker that knows `passwords` (account → password).

    For a broker configured some other way than `run_acl_check` does, e.g. from the shipped
    deploy/mosquitto.conf. `denied_publishes` is left 0: the log is complete only after exit.
    """
    started = time.monotonic()
    probe = _Probe(broker, passwords, timeout_s)
    try:
        result = probe.run(acl)
    finally:
        probe.close()
    return replace(result, elapsed_s=time.monotonic() - started)


class _Probe:
    """The clients of one check: the real controller adapter and battery, a dashboard, forgers."""

    def __init__(self, broker: MosquittoBroker, passwords: dict[str, str], timeout_s: float):
        self.broker = broker
        self.passwords = passwords
        self.timeout_s = timeout_s
        self.topics = Topics(f"rtp-battery/{SITE_ID}")
        self.run_id = secrets.token_hex(4)
        # The battery's clock is the wall clock at the start, held there: the probes take
        # seconds and must not straddle an hour end, after which every command is "other hour".
        self.wall_s = time.time()
        wall_s = self.wall_s
        self.battery = RecordingBattery(
            BatteryDevice(BatterySpec(), state_dir=None),
            self.settings("battery"),
            self.topics,
            f"acl-battery-{self.run_id}",
            clock=lambda: wall_s,
        )
        session = MqttSession(
            self.settings("controller"), self.topics, f"acl-controller-{self.run_id}"
        )
        self.link = MqttBatteryLink(session)
        self.clients: list[AccountClient] = []

    def settings(self, account: str) -> MqttSettings:
        return MqttSettings.model_validate(
            {
                "host": self.broker.host,
                "port": self.broker.port,
                "username": account,
                "password": self.passwords[account],
            }
        )

    def login(self, account: str, name: str, subscribe: str | None) -> AccountClient:
        client_id = f"acl-{name}-{self.run_id}"
        rec = AccountClient.connect(self.settings(account), client_id, subscribe, self.timeout_s)
        self.clients.append(rec)
        return rec

    def wait(self, predicate: Callable[[], object]) -> bool:
        return _wait(predicate, self.timeout_s)

    def applied(self, decision_id: str) -> bool:
        return decision_id in self.battery.device.state.applied_ids

    def command(self, action: str, decision_id: str) -> BatteryCommand:
        return command_now(self.wall_s, action, decision_id)

    def run(self, acl: str) -> AclCheckResult:
        """Legitimate traffic, then the forgeries, then barriers; collect what was seen."""
        topics, session, battery = self.topics, self.link.session, self.battery
        mode_requests: list[bytes] = []
        session.subscribe(topics.mode_set, lambda p, r: mode_requests.append(p), role="mode_set")
        battery.connect()
        session.start()
        dashboard = self.login("dashboard", "dashboard", "rtp-battery/#")
        forgers = {a: self.login(a, f"forger-{a}", None) for a in FORGERS}
        self.wait(session.connected.is_set)

        # 1. the controller commands; the battery applies it and reports
        first = self.command("charge", f"controller-1-{self.run_id}")
        self.command_and_report(first, dashboard, with_decision=True)
        controller_read_state = self.wait(lambda: self.controller_read(first.decision_id))
        # 2. every other account tries to command it; the controller tries to speak for it
        forged_ids, forged_state = self.forge(forgers)
        # 3. what a battery connecting now would obey: the retained command
        late = self.login("battery", "late-battery", topics.command)
        self.wait(lambda: late.payloads(topics.command))
        retained = late.payloads(topics.command)
        # 4. barriers after every forgery: a second command from the controller, a fresh state
        second = self.command("idle", f"controller-2-{self.run_id}")
        self.command_and_report(second, dashboard)
        # 5. the owner's mode: only Home Assistant's account may ask
        forged_modes, owner_request = self.ask_modes(forgers, mode_requests)
        session.publish(topics.mode, b'{"mode": "idle"}', queued=True)  # it may show the mode
        self.wait(lambda: dashboard.payloads(topics.mode))

        prefix = f"{topics.prefix}/"
        with dashboard.lock:
            dashboard_topics = frozenset(t.removeprefix(prefix) for t, _ in dashboard.messages)
        return AclCheckResult(
            acl=acl,
            controller_ids=(first.decision_id, second.decision_id),
            forged_ids=forged_ids,
            received_ids=tuple(battery.received),
            applied_ids=tuple(battery.device.state.applied_ids),
            retained_id=decision_id_of(retained[-1]) if retained else None,
            dashboard_topics=dashboard_topics,
            dashboard_states=tuple(self.states_read(dashboard)),
            forged_state_id=forged_state.applied_decision_id or "",
            controller_read_state=controller_read_state,
            mode_requests=tuple(mode_requests),
            owner_mode_request=owner_request,
            forged_mode_requests=forged_modes,
            denied_publishes=0,
            elapsed_s=0.0,
        )

    def command_and_report(
        self, command: BatteryCommand, dashboard: AccountClient, with_decision: bool = False
    ) -> None:
        """`command` (and its decision record) out, applied, reported, read by the dashboard."""
        self.link.publish_command(command)
        if with_decision:
            self.link.publish_decision(
                {"decision_id": command.decision_id, "action": command.action}
            )
        self.wait(lambda: self.applied(command.decision_id))
        self.battery.publish_state()
        self.wait(lambda: command.decision_id in self.states_read(dashboard))

    def controller_read(self, decision_id: str) -> bool:
        """The controller account's latest battery state reports `decision_id` applied."""
        state = self.link.latest_state()
        return state is not None and state.applied_decision_id == decision_id

    def states_read(self, dashboard: AccountClient) -> list[str | None]:
        """The applied decision id of every battery state the dashboard read."""
        return [applied_id_of(p) for p in dashboard.payloads(self.topics.state)]

    def ask_modes(
        self, forgers: dict[str, AccountClient], mode_requests: list[bytes]
    ) -> tuple[dict[str, bytes], bytes]:
        """Forged mode requests (by account), then the owner's (the barrier): both, once in."""
        forged_modes = {
            a: f'{{"mode": "discharge", "for_minutes": {k + 1}}}'.encode()
            for k, a in enumerate(("dashboard", "other", "battery"))
        }
        for account, payload in forged_modes.items():
            forgers[account].publish(self.topics.mode_set, payload, self.timeout_s)
        owner_request = b"idle"
        forgers["home-assistant"].publish(self.topics.mode_set, owner_request, self.timeout_s)
        self.wait(lambda: owner_request in mode_requests)
        return forged_modes, owner_request

    def forge(self, forgers: dict[str, AccountClient]) -> tuple[dict[str, str], BatteryState]:
        """Forged commands from every other account, and a state forged by the controller."""
        forged_ids = {account: f"forged-{account}-{self.run_id}" for account in FORGERS}
        for account, forger in forgers.items():
            payload = self.command("discharge", forged_ids[account]).to_json()
            forger.publish(self.topics.command, payload, self.timeout_s)
        forged_state = _forged_state(self.wall_s, f"forged-state-{self.run_id}")
        info = self.link.session.client.publish(
            self.topics.state, forged_state.to_json(), qos=1, retain=True
        )
        with contextlib.suppress(RuntimeError, ValueError):
            info.wait_for_publish(self.timeout_s)
        return forged_ids, forged_state

    def close(self) -> None:
        for client in self.clients:
            client.close()
        for paho in (self.link.session.client, self.battery.client):
            paho.disconnect()
            paho.loop_stop()


def _forged_state(now_s: float, decision_id: str) -> BatteryState:
    """A plausible `…/battery/state` (empty, discharging) that the battery never sent."""
    return BatteryState.model_validate(
        {
            "schema": 1,
            "charge_kwh": 0.0,
            "capacity_kwh": 13.5,
            "max_energy_per_hour_kwh": 5.0,
            "mode": "discharge",
            "applied_decision_id": decision_id,
            "as_of_utc": datetime.fromtimestamp(now_s, UTC),
        }
    )


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory(prefix="rtp-acl-") as tmp:
        result = run_acl_check(Path(tmp))
        print(result.summary())
        print(
            f"ok={result.ok} denied_publishes={result.denied_publishes} "
            f"elapsed_s={result.elapsed_s:.2f}"
        )
