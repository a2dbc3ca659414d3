"""`rtp-battery bridge powerwall` as a real process: real mosquitto, the real pypowerwall (local
mode, failover off) against an HTTPS gateway stand-in on 127.0.0.1 (strategy `mode`).

The bridge reads the owner's mode and reserve, turns the controller's commands into operation
writes, publishes the battery state from the gateway's state of charge, counts what it did on
its own /metrics, gives the owner's setting back on SIGTERM, and after a SIGKILL restores the
setting it had remembered rather than the forced one it finds. Every request the library made
is recorded: all went to the stand-in. The `dispatch` strategy (signed TEDAPI protobuf) is
checked on a recording of the library calls in tests/adapters/test_powerwall_bridge.py. Not
run on hardware.
"""

from __future__ import annotations

import json
import logging
import shutil
import signal
import time
from pathlib import Path

import pytest

from controller.adapters.powerwall.bridge import BridgeError
from controller.adapters.powerwall.gateway import open_gateway
from controller.app.publisher import command_for
from controller.core.actions import Action
from controller.core.decision import Decision
from controller.core.timestamps import HOUR_S, floor_hour
from controller.settings import load_settings
from simulator.faults.system_clock import spawn, stop_process
from simulator.world.powerwall_gateway import GatewayStandIn, GatewayState
from tests.conftest import Broker, Subscriber, free_port, metric_lines, wait_until

pytestmark = pytest.mark.skipif(
    shutil.which("mosquitto") is None,
    reason="mosquitto not installed: apt-get install mosquitto (.ci/run does)",
)
PREFIX = "rtp-battery/pw"


def _config(tmp_path: Path, broker: Broker, host: str, metrics_port: int = 0) -> Path:
    path = tmp_path / "bridge.toml"
    path.write_text(
        f'site_id = "pw"\nstate_dir = "{tmp_path / "state"}"\n'
        f'[mqtt]\nhost = "{broker.host}"\nport = {broker.port}\n'
        "[battery]\nreserve_percent = 30\n"
        f'[powerwall]\nhost = "{host}"\npassword = "customer-pw"\npoll_s = 1\n'
        f"metrics_port = {metrics_port}\n"
    )
    return path


def _metric(port: int, line_start: str) -> float | None:
    """One sample of the bridge's real /metrics (None while it does not serve it yet)."""
    try:
        lines = metric_lines(port, line_start + " ")
    except OSError:
        return None
    return float(lines[0].split()[-1]) if lines else None


def _command(subscriber: Subscriber, action: str, decision_id: str) -> None:
    now = time.time()
    hour = floor_hour(int(now))
    decision = Decision(
        hour, decision_id, Action.from_wire_name(action), "policy", "m", 6.0, (), None, now,
        slot_s=HOUR_S,
    )  # fmt: skip
    subscriber.publish(f"{PREFIX}/battery/command", command_for(decision, now).to_json())


def _state(subscriber: Subscriber) -> dict[str, object] | None:
    raw = subscriber.last(f"{PREFIX}/battery/state")
    return None if raw is None else dict(json.loads(raw))


def test_the_bridge_drives_the_gateway_and_gives_it_back(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    state = GatewayState(soe_percent=50.0, mode="self_consumption", reserve_percent=20.0)
    with GatewayStandIn(state) as gateway:
        metrics_port = free_port()
        config = _config(tmp_path, mosquitto, gateway.host, metrics_port)
        bridge = spawn(["bridge", "powerwall", "--config", str(config)], tmp_path / "bridge.log")
        try:
            wait_until(lambda: (s := _state(subscriber)) and s["charge_kwh"] == 6.75, 30, "state")
            _command(subscriber, "charge", "c1")
            wait_until(state.operations, 30, "the charge reaching the gateway")
            assert state.operations()[-1] == {
                "backup_reserve_percent": 20.0, "real_mode": "backup"
            }  # fmt: skip
            wait_until(
                lambda: (s := _state(subscriber)) and s["applied_decision_id"] == "c1", 30, "c1"
            )
            subscriber.publish(f"{PREFIX}/battery/command", b"{not a command")
            commands = "rtp_battery_bridge_commands_total"
            rejected = commands + '{outcome="rejected"}'
            wait_until(lambda: _metric(metrics_port, rejected) == 1, 30, "the rejection counted")
            assert _metric(metrics_port, commands + '{outcome="applied"}') == 1
            assert _metric(metrics_port, "rtp_battery_bridge_forced") == 1
            assert _metric(metrics_port, "rtp_battery_bridge_mqtt_connected") == 1
            assert _metric(metrics_port, "rtp_battery_bridge_charge_kwh") == 6.75
            age = _metric(metrics_port, "rtp_battery_bridge_state_age_seconds")
            assert age is not None and 0 <= age < 10  # polled every second
            state.soe_percent = 64.0
            _command(subscriber, "discharge", "d1")  # down to the reserve (30 % > the owner's)
            wait_until(lambda: len(state.operations()) >= 2, 30, "the discharge")
            assert state.operations()[-1]["real_mode"] == "self_consumption"
            assert state.operations()[-1]["backup_reserve_percent"] == 30
            wait_until(
                lambda: (s := _state(subscriber)) and s["charge_kwh"] == 8.64, 30, "new charge"
            )
        finally:
            assert stop_process(bridge) == 0, (tmp_path / "bridge.log").read_text()[-2000:]
        assert state.operations()[-1] == {
            "backup_reserve_percent": 20.0, "real_mode": "self_consumption"
        }  # fmt: skip  # the owner's own, back on SIGTERM
        assert subscriber.last(f"{PREFIX}/battery/availability") == b"offline"
        assert not (tmp_path / "state" / "powerwall" / "owner_setting.json").exists()
        paths = {path for _, path, _ in state.requests}
        assert paths <= {"/api/login/Basic", "/api/status", "/api/operation",
                         "/api/system_status/soe", "/api/meters/aggregates"}  # fmt: skip
        assert "/api/meters/aggregates" in paths  # the home's power, for the meter reads

        # a SIGKILLed bridge leaves the gateway forced; the next one restores the owner's
        bridge = spawn(["bridge", "powerwall", "--config", str(config)], tmp_path / "bridge.log")
        try:
            _command(subscriber, "charge", "c2")
            wait_until(lambda: state.mode == "backup", 30, "the forced mode")
            bridge.send_signal(signal.SIGKILL)
            bridge.wait(10)
            done = len(state.operations())
            bridge = spawn(["bridge", "powerwall", "--config", str(config)], tmp_path / "b2.log")
            wait_until(lambda: len(state.operations()) > done, 30, "the restore at start")
            assert state.operations()[done] == {
                "backup_reserve_percent": 20.0, "real_mode": "self_consumption"
            }  # fmt: skip
        finally:
            stop_process(bridge)


def test_an_unreachable_gateway_is_an_error_not_a_fall_back_to_the_cloud(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """pypowerwall's failover would try FleetAPI and Tesla's cloud next: it is off."""
    settings = load_settings(
        None,
        state_dir=tmp_path,
        powerwall={"host": f"127.0.0.1:{free_port()}", "password": "x", "timeout_s": 2},
    )
    with caplog.at_level(logging.DEBUG), pytest.raises(BridgeError, match="cannot log in"):
        open_gateway(settings.powerwall, settings.state_dir)
    said = caplog.text.lower()
    assert "fleetapi mode" not in said and "cloud mode" not in said, caplog.text
    with pytest.raises(BridgeError, match=r"powerwall\.host is not set"):
        open_gateway(load_settings(None, state_dir=tmp_path).powerwall, tmp_path)
