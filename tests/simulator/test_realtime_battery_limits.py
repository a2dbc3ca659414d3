"""The wall-clock battery's limits (issue item 11): the time scale is bounded, one advance costs
at most one model step however far the clock went, a command applies from when it arrives,
every metric has a value from the start, and a /metrics port in use is a typed error. Clocks
are injected; MQTT is a real mosquitto and the port a real socket."""

from __future__ import annotations

import math
import socket
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from prometheus_client import generate_latest

from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY, StepResult
from controller.errors import PortBindError
from controller.wire.messages import BatteryCommand
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics
from simulator.world.battery_device import BatteryDevice
from simulator.world.realtime_battery import (
    MAX_TIME_SCALE,
    RealtimeBattery,
    check_time_scale,
    time_scale_argument,
)
from tests.conftest import Broker, Subscriber, wait_until

HOUR = datetime(2025, 6, 1, 17, tzinfo=UTC)
TOPICS = Topics("rtp-battery/limits")


class CountingDevice(BatteryDevice):
    """A real device that counts model steps (the cost of an advance)."""

    steps = 0

    def step(self, action: Action, fraction_of_hour: float = 1.0) -> StepResult:
        self.steps += 1
        if self.steps > 10:
            raise AssertionError("advance walked the interval hour by hour")
        return super().step(action, fraction_of_hour)


def _battery(
    clock: dict[str, float],
    device: BatteryDevice | None = None,
    time_scale: float = 1.0,
    mqtt: MqttSettings | None = None,
) -> RealtimeBattery:
    return RealtimeBattery(
        device or BatteryDevice(PAPER_BATTERY, None),
        mqtt or MqttSettings(host="127.0.0.1", port=1),
        TOPICS,
        "limits-test",
        time_scale,
        clock=lambda: clock["t"],
    )


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, 1e12, MAX_TIME_SCALE * 1.001])
def test_time_scale_outside_the_bounds_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match=r"\(0, 3600\]"):
        check_time_scale(bad)
    with pytest.raises(ValueError, match=r"\(0, 3600\]"):
        _battery({"t": HOUR.timestamp()}, time_scale=bad)


def test_time_scale_argument_is_an_argparse_usage_error() -> None:
    import argparse

    assert time_scale_argument("3600") == MAX_TIME_SCALE
    assert time_scale_argument("0.5") == 0.5
    for text in ("0", "-2", "nan", "inf", "1e12", "fast"):
        with pytest.raises(argparse.ArgumentTypeError):
            time_scale_argument(text)


def test_one_advance_is_one_model_step_however_far_the_clock_jumped(tmp_path: Path) -> None:
    """A suspended laptop, or the largest scale: ten simulated years cost one step, not 87,600."""
    clock = {"t": (HOUR + timedelta(minutes=30)).timestamp()}
    device = CountingDevice(PAPER_BATTERY, tmp_path)
    sim = _battery(clock, device, time_scale=MAX_TIME_SCALE)
    device.state.mode = Action.CHARGE  # as if a command for this hour had been applied
    clock["t"] += 10 * 365 * 24 * 3600 / MAX_TIME_SCALE
    sim.advance()
    assert device.steps == 1
    assert device.state.charge_kwh == pytest.approx(2.5)  # the half hour left of the command
    assert device.state.mode is Action.IDLE
    sim.advance()  # nothing left to apply
    assert device.steps == 1


def _command(hour: datetime, decision_id: str) -> bytes:
    return BatteryCommand.model_validate(
        {
            "schema": 1,
            "hour_start_utc": hour,
            "action": "charge",
            "decision_id": decision_id,
            "issued_at_utc": hour,
            "valid_until_utc": hour + timedelta(hours=1),
            "reason": "policy",
            "model_id": "m",
        }
    ).to_json()


def test_a_command_applies_from_its_arrival_even_when_the_last_advance_was_last_hour(
    mosquitto: Broker, subscriber: Subscriber
) -> None:
    """Without settling first, the charge went into the rest of the previous hour."""
    clock = {"t": (HOUR - timedelta(minutes=10)).timestamp()}
    sim = _battery(clock, mqtt=MqttSettings(host=mosquitto.host, port=mosquitto.port))
    sim.connect()
    try:
        wait_until(lambda: subscriber.last(TOPICS.battery_availability) == b"online", 5, "online")
        clock["t"] = (HOUR + timedelta(minutes=3)).timestamp()  # no advance since 16:50
        subscriber.publish(TOPICS.command, _command(HOUR, "limits:17"))
        wait_until(
            lambda: (
                sim.metrics.registry.get_sample_value(
                    "rtp_battery_sim_commands_total", {"result": "applied"}
                )
                == 1
            ),
            5,
            "command applied",
        )
        clock["t"] += 30 * 60
        sim.advance()
        assert sim.device.state.charge_kwh == pytest.approx(2.5)  # 30 min at 5 kW, in hour 17
    finally:
        sim.client.disconnect()
        sim.client.loop_stop()


def test_every_metric_has_a_value_from_the_start_and_state_age_follows_publishing() -> None:
    clock = {"t": HOUR.timestamp()}
    sim = _battery(clock, time_scale=60.0)
    text = generate_latest(sim.metrics.registry).decode()
    assert "rtp_battery_sim_state_age_seconds" in text
    assert "NaN" not in text
    registry = sim.metrics.registry
    assert registry.get_sample_value("rtp_battery_sim_charge_kwh") == 0.0
    assert registry.get_sample_value("rtp_battery_sim_state_age_seconds") == 0.0
    clock["t"] += 2  # two real seconds = two simulated minutes
    assert registry.get_sample_value("rtp_battery_sim_state_age_seconds") == pytest.approx(120)
    sim.publish_state()  # not connected: paho queues it; the metric is what is tested
    assert registry.get_sample_value("rtp_battery_sim_state_age_seconds") == pytest.approx(0)
    clock["t"] += 0.5
    assert registry.get_sample_value("rtp_battery_sim_state_age_seconds") == pytest.approx(30)


def test_metrics_on_a_port_in_use_is_a_port_bind_error() -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        sim = _battery({"t": HOUR.timestamp()})
        with pytest.raises(PortBindError, match="already in use") as error:
            sim.serve_metrics("127.0.0.1", port)
    assert error.value.port == port and "simulated battery" in str(error.value)
    with pytest.raises(PortBindError, match=r"0\.\.65535"):
        sim.serve_metrics("127.0.0.1", 99999)
    assert 0 < sim.serve_metrics("127.0.0.1", 0) <= 65535
    sim.stop_metrics()
