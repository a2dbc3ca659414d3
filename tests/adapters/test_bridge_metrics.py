"""The Powerwall bridge's metrics (adapters/prometheus/bridge_metrics.py), fed by the bridge's
service on a recording of the library calls: every way the gateway can fail is counted by
kind, a command by its outcome, and a silent gateway shows as an ageing state, never a fresh
one. The same metrics are scraped from the real process in
tests/integration/test_powerwall_bridge.py."""

from __future__ import annotations

import math
from typing import Any

import pytest
from prometheus_client import generate_latest

from controller.adapters.powerwall.bridge import PowerwallBridge
from controller.adapters.powerwall.service import BridgeService
from controller.adapters.prometheus.bridge_metrics import BridgeMetrics
from controller.settings import load_settings
from tests.adapters.test_powerwall_bridge import HOUR, RecordingGateway, _command


class _RaisingGateway(RecordingGateway):
    def dispatch_battery_power(self, power_watts: float, duration_seconds: int) -> Any:
        raise RuntimeError("TEDAPI said no")


def _value(metrics: BridgeMetrics, line_start: str) -> float:
    for line in generate_latest(metrics.registry).decode().splitlines():
        if line.startswith(line_start + " "):
            return float(line.split()[-1])
    raise AssertionError(f"{line_start} not served")


def _service(
    gateway: RecordingGateway, now: list[float], tmp_path: Any
) -> tuple[BridgeService, BridgeMetrics]:
    metrics = BridgeMetrics(lambda: now[0])
    bridge = PowerwallBridge(gateway, "dispatch", 13.5, 5.0, 30.0)
    bridge.start()
    settings = load_settings(None, state_dir=tmp_path)
    return BridgeService(settings, bridge, lambda: now[0], metrics), metrics


def test_commands_are_counted_by_outcome_and_forcing_is_seen(tmp_path: Any) -> None:
    now = [HOUR + 30.0]
    service, metrics = _service(RecordingGateway(), now, tmp_path)
    assert _value(metrics, "rtp_battery_bridge_forced") == 0
    service._handle(_command("charge", "c1"))
    service._handle(_command("charge", "c1"))
    service._handle(b"{not json")
    assert _value(metrics, 'rtp_battery_bridge_commands_total{outcome="applied"}') == 1
    assert _value(metrics, 'rtp_battery_bridge_commands_total{outcome="duplicate"}') == 1
    assert _value(metrics, 'rtp_battery_bridge_commands_total{outcome="rejected"}') == 1
    assert _value(metrics, "rtp_battery_bridge_forced") == 1
    assert _value(metrics, "rtp_battery_bridge_charge_kwh") == pytest.approx(8.1)
    now[0] += 20
    assert _value(metrics, "rtp_battery_bridge_state_age_seconds") == pytest.approx(20)
    service.bridge.release("stop")
    assert _value(metrics, "rtp_battery_bridge_forced") == 0


def test_every_gateway_failure_is_counted_by_kind(tmp_path: Any) -> None:
    now = [HOUR + 30.0]
    gateway = RecordingGateway()
    service, metrics = _service(gateway, now, tmp_path)
    gateway.refuse = True
    service._handle(_command("charge", "c1"))  # refused; the release that follows succeeds
    assert _value(metrics, 'rtp_battery_bridge_gateway_failures_total{kind="drive_refused"}') == 1
    assert _value(metrics, 'rtp_battery_bridge_commands_total{outcome="failed"}') == 1

    raising, now = _RaisingGateway(), [HOUR + 30.0]
    service, metrics = _service(raising, now, tmp_path)
    service._handle(_command("charge", "c2"))
    assert _value(metrics, 'rtp_battery_bridge_gateway_failures_total{kind="raised"}') == 1
    assert _value(metrics, 'rtp_battery_bridge_commands_total{outcome="failed"}') == 1
    assert raising.calls[-1] == ("resume", None)  # given back after the raise

    mode_gateway = RecordingGateway(tedapi_mode="off")
    metrics = BridgeMetrics(lambda: now[0])
    bridge = PowerwallBridge(mode_gateway, "mode", 13.5, 5.0, 0.0, metrics.gateway_failed)
    bridge.start()
    mode_gateway.refuse = True
    assert not bridge.release("stop")
    assert _value(metrics, 'rtp_battery_bridge_gateway_failures_total{kind="restore_refused"}') == 1


def test_a_silent_gateway_ages_and_is_counted_once_per_poll(tmp_path: Any) -> None:
    now = [HOUR + 30.0]
    gateway = RecordingGateway()
    service, metrics = _service(gateway, now, tmp_path)
    assert math.isnan(_value(metrics, "rtp_battery_bridge_state_age_seconds"))
    service._poll()
    gateway.soe_percent = None
    now[0] += 60
    service._poll()
    service._poll()
    assert _value(metrics, 'rtp_battery_bridge_gateway_failures_total{kind="no_charge"}') == 2
    assert math.isnan(_value(metrics, "rtp_battery_bridge_charge_kwh"))
    assert _value(metrics, "rtp_battery_bridge_state_age_seconds") == pytest.approx(60)
