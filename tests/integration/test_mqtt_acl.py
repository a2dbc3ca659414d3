"""The shipped mosquitto ACL (deploy/mosquitto.acl) on a real mosquitto with one account per
role: only the controller account can command the battery, only the battery account can speak
for it, and the read-only accounts read but change nothing.

The probes are simulator/faults/acl_check.py. Two controls show they are not vacuous: without
the ACL every forgery gets through, and with an empty ACL the legitimate traffic is lost too —
so the forgery tests fail if deploy/mosquitto.acl is absent, empty or not loaded.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.wire.mqtt_settings import MqttSettings
from simulator.faults.acl_accounts import AccountClient, write_password_file
from simulator.faults.acl_check import (
    FORGERS,
    SHIPPED_ACL,
    AclCheckResult,
    check_broker,
    run_acl_check,
)
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.shared_data import REPO_ROOT
from simulator.world.embedded_broker import free_port
from tests.conftest import wait_until, world_readable_dir

pytestmark = pytest.mark.skipif(
    shutil.which("mosquitto") is None or shutil.which("mosquitto_passwd") is None,
    reason="mosquitto not installed (.ci/run installs it)",
)


@pytest.fixture(scope="module")
def shared_dir() -> Iterator[Path]:
    """`world_readable_dir` for the module's one ACL run."""
    with world_readable_dir("rtp-acl-") as path:
        yield path


@pytest.fixture(scope="module")
def check(shared_dir: Path) -> AclCheckResult:
    """One run of every probe against the shipped ACL (well under a second)."""
    return run_acl_check(shared_dir / "shipped", SHIPPED_ACL)


def test_a_third_accounts_forged_command_never_reaches_the_battery(
    check: AclCheckResult,
) -> None:
    for account in ("other", "dashboard", "home-assistant"):
        assert check.forged_ids[account] not in check.received_ids, account
    assert check.forged_applied == ()
    assert check.received_ids == check.controller_ids  # exactly the controller's, in order
    assert check.applied_ids == check.controller_ids
    assert not check.forged_retained  # a battery connecting later obeys the controller too
    assert check.retained_id == check.controller_ids[0]


def test_the_battery_account_cannot_publish_a_command(check: AclCheckResult) -> None:
    assert check.controller_applied  # the battery was listening all along
    assert check.forged_ids["battery"] not in check.received_ids
    assert check.forged_ids["battery"] not in check.applied_ids


def test_the_dashboard_reads_state_and_decision_but_its_publish_is_dropped(
    check: AclCheckResult,
) -> None:
    assert check.dashboard_can_read
    assert {"battery/state", "controller/decision", "battery/command"} <= check.dashboard_topics
    assert check.forged_ids["dashboard"] not in check.received_ids
    assert check.retained_id != check.forged_ids["dashboard"]


def test_the_controller_account_cannot_forge_battery_state(check: AclCheckResult) -> None:
    assert not check.forged_state_seen
    # what readers of …/battery/state did get: the battery's own reports, one per command
    assert check.dashboard_states == check.controller_ids
    assert check.controller_read_state  # …and the controller account can read them


def test_only_home_assistants_account_sets_the_owners_mode(check: AclCheckResult) -> None:
    assert check.owner_mode_reached_controller
    assert check.forged_modes_received == ()
    assert check.mode_requests == (check.owner_mode_request,)
    assert "controller/mode" in check.dashboard_topics  # the controller may publish the mode


def test_the_broker_denied_exactly_the_forgeries(check: AclCheckResult) -> None:
    # four forged commands, one forged state, three forged mode requests; nothing legitimate
    forged_modes = len(check.forged_mode_requests)
    assert check.denied_publishes == len(FORGERS) + 1 + forged_modes
    assert check.ok, check.summary()


def test_control_without_the_acl_every_forgery_gets_through(shared_dir: Path) -> None:
    """The state before this ACL shipped: the same probes see every forgery succeed."""
    bare = run_acl_check(shared_dir / "no-acl", acl=None)
    assert set(bare.forged_applied) == set(FORGERS)
    assert set(bare.forged_modes_received) == set(bare.forged_mode_requests)
    assert bare.forged_retained
    assert bare.forged_state_seen
    assert not bare.ok


def test_control_an_empty_acl_denies_the_controller_too(shared_dir: Path) -> None:
    """So the positive checks (controller applied, dashboard reads) are real, not defaults."""
    empty = shared_dir / "empty.acl"
    empty.write_text("")
    denied = run_acl_check(shared_dir / "empty-acl", acl=empty, timeout_s=0.5)
    assert not denied.controller_applied
    assert not denied.dashboard_can_read
    assert not denied.ok


def test_the_shipped_conf_loads_beside_debians_main_conf_and_enforces_the_acl(
    shared_dir: Path,
) -> None:
    """deploy/mosquitto.conf goes to conf.d/, included by Debian's mosquitto.conf, which sets
    persistence_location already (a second one is a fatal error). Only the paths and the
    port are changed here."""
    root = shared_dir / "debian"
    (root / "conf.d").mkdir(parents=True)
    (root / "data").mkdir()
    root.chmod(0o755)
    (root / "data").chmod(0o777)
    passwords = write_password_file(root / "rtp-battery.passwd")
    shutil.copy(SHIPPED_ACL, root / "rtp-battery.acl")
    (root / "rtp-battery.acl").chmod(0o644)
    port = free_port()
    shipped = (REPO_ROOT / "deploy" / "mosquitto.conf").read_text(encoding="utf-8")
    assert "acl_file /etc/mosquitto/rtp-battery.acl" in shipped
    conf = (
        shipped.replace("/etc/mosquitto/", f"{root}/")
        .replace("/var/lib/mosquitto/", f"{root}/data/")
        .replace("listener 1883 ", f"listener {port} ")
    )
    (root / "conf.d" / "rtp-battery.conf").write_text(conf)
    main = root / "mosquitto.conf"
    main.write_text(
        f"persistence true\npersistence_location {root}/data/\nlog_dest stdout\n"
        f"include_dir {root}/conf.d\n"
    )
    for path in (root / "conf.d" / "rtp-battery.conf", main):
        path.chmod(0o644)
    broker = MosquittoBroker("127.0.0.1", port, main, log=root / "mosquitto.log")
    broker.start()  # raises when mosquitto exits on a config error
    try:
        result = check_broker(broker, passwords, "deploy/mosquitto.conf")
    finally:
        broker.stop()
    assert result.ok, result.summary()
    assert "Error" not in (root / "mosquitto.log").read_text()


def test_only_the_replay_account_moves_the_simulated_clock(shared_dir: Path) -> None:
    """A real battery must not be able to drive a controller run with clock = "mqtt"."""
    root = shared_dir / "replay"
    root.mkdir()
    root.chmod(0o755)
    passwords = write_password_file(root / "passwd", ("controller", "battery", "replay"))
    shutil.copy(SHIPPED_ACL, root / "acl")
    (root / "acl").chmod(0o644)
    broker = MosquittoBroker.start_in(
        root / "broker",
        f"password_file {root / 'passwd'}\nacl_file {root / 'acl'}\n",
        anonymous=False,
    )

    def login(account: str, subscribe: str | None) -> AccountClient:
        settings = MqttSettings.model_validate(
            {
                "host": broker.host,
                "port": broker.port,
                "username": account,
                "password": passwords[account],
            }
        )
        return AccountClient.connect(settings, f"test-{account}", subscribe, 5.0)

    clock = "rtp-battery/home/sim/clock"
    ack = "rtp-battery/home/sim/ack"
    clients = [login("controller", clock), login("battery", None), login("replay", ack)]
    controller, battery, replay = clients
    try:
        battery.publish(clock, b"from-battery", 5.0)
        replay.publish(clock, b"from-replay", 5.0)  # the barrier: after the battery's
        wait_until(lambda: controller.payloads(clock), 5, "the replay's clock")
        assert controller.payloads(clock) == [b"from-replay"]
        battery.publish(ack, b"from-battery", 5.0)  # a battery cannot fake "tick over" either
        controller.publish(ack, b"from-controller", 5.0)
        wait_until(lambda: replay.payloads(ack), 5, "the controller's acknowledgement")
        assert replay.payloads(ack) == [b"from-controller"]
    finally:
        for client in clients:
            client.close()
        broker.stop()
