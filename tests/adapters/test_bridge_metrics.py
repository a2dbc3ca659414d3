"""The Powerwall bridge's metrics (adapters/prometheus/bridge_metrics.py), fed by the bridge's
service on a recording of the library calls and a real mosquitto: a command is counted once by
its outcome, every way the gateway can fail is counted by kind, a Powerwall whose restore was
refused still shows as forced (and each poll retries), and a state that never reached the
broker or a silent gateway shows as ageing, never fresh. The same metrics are scraped from the
real process in tests/integration/test_powerwall_bridge.py."""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from prometheus_client import generate_latest

from controller.adapters.powerwall.bridge import PowerwallBridge, Strategy
from controller.adapters.prometheus.bridge_metrics import (
    COMMAND_OUTCOMES,
    GATEWAY_FAILURES,
    BridgeMetrics,
)
from controller.powerwall_bridge import BridgeService
from controller.settings import load_settings
from tests.adapters.powerwall_recording import HOUR, RecordingGateway, command_payload
from tests.conftest import Broker, Subscriber, wait_until

COMMANDS = "rtp_battery_bridge_commands_total"
FAILURES = "rtp_battery_bridge_gateway_failures_total"


class _RaisingGateway(RecordingGateway):
    """Raises on the calls named in `raising` (pypowerwall re-raises some library errors);
    `level` answers `levels_left` more reads first."""

    raising: set[str]
    levels_left: int

    def __init__(self, raising: set[str], levels_left: int = 0, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.raising, self.levels_left = raising, levels_left

    def dispatch_battery_power(self, power_watts: float, duration_seconds: int) -> Any:
        if "dispatch" in self.raising:
            raise RuntimeError("TEDAPI said no")
        return super().dispatch_battery_power(power_watts, duration_seconds)

    def level(self, scale: bool = False) -> float | None:
        if "level" in self.raising:
            if self.levels_left <= 0:
                raise TimeoutError("the gateway did not answer")
            self.levels_left -= 1
        return super().level(scale)


def _value(metrics: BridgeMetrics, sample: str) -> float:
    for line in generate_latest(metrics.registry).decode().splitlines():
        if line.startswith(sample + " "):
            return float(line.split()[-1])
    raise AssertionError(f"{sample} not served")


def _counts(metrics: BridgeMetrics) -> dict[str, float]:
    """Every outcome and failure kind, so a test sees what else moved, not just its label."""
    counts = {o: _value(metrics, f'{COMMANDS}{{outcome="{o}"}}') for o in COMMAND_OUTCOMES}
    counts |= {k: _value(metrics, f'{FAILURES}{{kind="{k}"}}') for k in GATEWAY_FAILURES}
    return {name: n for name, n in counts.items() if n}


class _Services:
    """Bridge services on a recording gateway; `online=True` ones are connected to mosquitto."""

    def __init__(self, broker: Broker, tmp_path: Path) -> None:
        self.broker, self.tmp_path = broker, tmp_path
        self.now = [HOUR + 30.0]
        self.started: list[BridgeService] = []

    def make(
        self, gateway: RecordingGateway, strategy: Strategy = "dispatch", online: bool = True
    ) -> tuple[BridgeService, BridgeMetrics]:
        metrics = BridgeMetrics(lambda: self.now[0])
        bridge = PowerwallBridge(gateway, strategy, 13.5, 5.0, 30.0)
        settings = load_settings(
            None,
            state_dir=self.tmp_path,
            mqtt={"host": self.broker.host, "port": self.broker.port},
        )
        service = BridgeService(settings, bridge, lambda: self.now[0], metrics)
        bridge.start()
        if online:
            service.client.connect(self.broker.host, self.broker.port)
            service.client.loop_start()
            self.started.append(service)
            wait_until(service.connected.is_set, 10, "the bridge's broker connection")
        return service, metrics

    def stop(self) -> None:
        for service in self.started:
            service.client.disconnect()
            service.client.loop_stop()


@pytest.fixture
def services(mosquitto: Broker, tmp_path: Path) -> Iterator[_Services]:
    made = _Services(mosquitto, tmp_path)
    yield made
    made.stop()


def test_commands_are_counted_once_by_outcome_and_forcing_is_seen(services: _Services) -> None:
    service, metrics = services.make(RecordingGateway())
    assert _value(metrics, "rtp_battery_bridge_forced") == 0
    assert _value(metrics, "rtp_battery_bridge_mqtt_connected") == 1
    service._handle(command_payload("charge", "c1"))
    service._handle(command_payload("charge", "c1"))
    service._handle(b"{not json")
    assert _counts(metrics) == {"applied": 1, "duplicate": 1, "rejected": 1}
    assert _value(metrics, "rtp_battery_bridge_forced") == 1
    assert _value(metrics, "rtp_battery_bridge_charge_kwh") == pytest.approx(8.1)  # 60 %
    services.now[0] += 20
    assert _value(metrics, "rtp_battery_bridge_state_age_seconds") == pytest.approx(20)
    assert service.bridge.release("stop")
    assert _value(metrics, "rtp_battery_bridge_forced") == 0


def test_a_failed_state_read_after_an_applied_command_neither_undoes_nor_recounts_it(
    services: _Services,
) -> None:
    gateway = _RaisingGateway(set())
    service, metrics = services.make(gateway)
    gateway.raising, gateway.levels_left = {"level"}, 1  # the command's read passes, the next not
    service._handle(command_payload("charge", "c1"))
    assert _counts(metrics) == {"applied": 1, "raised": 1}
    assert service.bridge.applied is not None and gateway.calls[-1][0] == "dispatch"
    assert math.isnan(_value(metrics, "rtp_battery_bridge_charge_kwh"))  # unknown, not old


def test_every_gateway_failure_is_counted_by_kind(services: _Services) -> None:
    gateway = RecordingGateway()
    service, metrics = services.make(gateway)
    gateway.refuse = True
    service._handle(command_payload("charge", "c1"))  # refused; the release that follows succeeds
    assert _counts(metrics) == {"failed": 1, "drive_refused": 1}
    assert _value(metrics, "rtp_battery_bridge_forced") == 0

    raising = _RaisingGateway({"dispatch"})
    service, metrics = services.make(raising)
    service._handle(command_payload("charge", "c2"))
    assert _counts(metrics) == {"failed": 1, "raised": 1}
    assert raising.calls[-1] == ("resume", None)  # given back after the raise


def test_a_refused_restore_stays_forced_and_each_poll_retries(services: _Services) -> None:
    gateway = RecordingGateway(tedapi_mode="off")
    service, metrics = services.make(gateway, "mode")
    service._handle(command_payload("charge", "c1"))
    gateway.refuse = True
    assert not service.bridge.release("stop")
    assert _counts(metrics) == {"applied": 1, "restore_refused": 1}
    assert _value(metrics, "rtp_battery_bridge_forced") == 1  # the gateway may still be forced
    service._poll()  # still refused: counted again, still forced
    assert _counts(metrics)["restore_refused"] == 2
    gateway.refuse = False
    service._poll()
    assert gateway.calls[-1] == ("set_operation", ("autonomous", 20.0))  # the owner's own
    assert _value(metrics, "rtp_battery_bridge_forced") == 0


def test_a_restore_that_raises_stays_forced_and_is_retried(services: _Services) -> None:
    """The library raised instead of refusing: the restore may not have happened either."""
    gateway = _RaisingGateway({"dispatch"})
    service, metrics = services.make(gateway)
    gateway.resume_battery_operation = _raise  # type: ignore[method-assign]
    service._handle(command_payload("charge", "c1"))  # the drive raises, then the release does too
    assert _counts(metrics) == {"failed": 1, "raised": 2}
    assert _value(metrics, "rtp_battery_bridge_forced") == 1
    del gateway.resume_battery_operation  # the gateway answers again
    service._poll()
    assert gateway.calls[-1] == ("resume", None)
    assert _value(metrics, "rtp_battery_bridge_forced") == 0


def _raise() -> Any:
    raise ConnectionError("the gateway reset the connection")


def test_a_silent_gateway_ages_and_is_counted_at_each_poll(services: _Services) -> None:
    gateway = RecordingGateway()
    service, metrics = services.make(gateway)
    assert math.isnan(_value(metrics, "rtp_battery_bridge_state_age_seconds"))
    service._poll()
    gateway.soe_percent = None
    services.now[0] += 60
    service._poll()
    service._poll()
    assert _counts(metrics) == {"no_charge": 2}
    assert math.isnan(_value(metrics, "rtp_battery_bridge_charge_kwh"))
    assert _value(metrics, "rtp_battery_bridge_state_age_seconds") == pytest.approx(60)


def test_a_state_the_broker_never_got_does_not_look_fresh(services: _Services) -> None:
    service, metrics = services.make(RecordingGateway(), online=False)
    service._poll()
    assert _value(metrics, "rtp_battery_bridge_charge_kwh") == pytest.approx(8.1)  # it was read
    assert math.isnan(_value(metrics, "rtp_battery_bridge_state_age_seconds"))  # never sent
    assert _value(metrics, "rtp_battery_bridge_mqtt_connected") == 0


def test_a_charge_that_is_not_one_is_counted_logged_once_and_never_published(
    services: _Services, subscriber: Subscriber, caplog: pytest.LogCaptureFixture
) -> None:
    """NaN used to reach the broker as 0.0 kWh with `no_charge` at 0, and 150 % as full."""
    gateway = RecordingGateway()
    service, metrics = services.make(gateway)
    state_topic = service.topics.state
    service._poll()  # a good state first
    wait_until(lambda: subscriber.count(state_topic) == 1, 10, "the first state")
    caplog.set_level(logging.WARNING, logger="controller.powerwall_bridge")
    for reading in (math.nan, 150.0, -3.0, math.inf):
        gateway.soe_percent = reading
        service._poll()
    assert _counts(metrics) == {"no_charge": 4}
    assert math.isnan(_value(metrics, "rtp_battery_bridge_charge_kwh"))
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "nan" in warnings[0]  # once, saying what the gateway said
    gateway.soe_percent = 40.0  # good again; published after the bad ones, on the same link
    service._poll()
    wait_until(lambda: subscriber.count(state_topic) == 2, 10, "the state after recovery")
    assert json.loads(subscriber.messages[state_topic][-1])["charge_kwh"] == pytest.approx(5.4)
    assert subscriber.count(state_topic) == 2  # none of the four bad readings was published
    gateway.soe_percent = math.nan  # a new run of bad readings is logged again, once
    service._poll()
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2 and _counts(metrics) == {"no_charge": 5}
