"""The wall-clock battery on a real broker, with an injected clock."""

from datetime import UTC, datetime, timedelta
from pathlib import Path

from controller.adapters.mqtt.bus import Topics
from controller.core.battery import PAPER_BATTERY
from controller.messages import BatteryCommand, parse_state
from controller.settings import MqttSettings
from simulator.world.battery_device import BatteryDevice
from simulator.world.realtime_battery import RealtimeBattery
from tests.conftest import Broker, Subscriber, wait_until

HOUR = datetime(2025, 6, 1, 17, tzinfo=UTC)


def test_applies_the_commanded_mode_continuously_and_idles_after_the_hour(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    clock = {"t": (HOUR + timedelta(minutes=3)).timestamp()}
    topics = Topics("rtp-battery/rt")
    sim = RealtimeBattery(
        BatteryDevice(PAPER_BATTERY, tmp_path),
        MqttSettings(host=mosquitto.host, port=mosquitto.port),
        topics,
        "battery-test",
        clock=lambda: clock["t"],
    )
    sim.connect()
    wait_until(lambda: subscriber.last(topics.battery_availability) == b"online", 5, "online")
    command = BatteryCommand.model_validate(
        {
            "schema": 1,
            "hour_start_utc": HOUR,
            "action": "charge",
            "decision_id": "rt:17",
            "issued_at_utc": HOUR,
            "valid_until_utc": HOUR + timedelta(hours=1),
            "reason": "policy",
            "model_id": "m",
        }
    )
    subscriber.publish(topics.command, command.to_json())

    def applied() -> float:
        return (
            sim.metrics.registry.get_sample_value(
                "rtp_battery_sim_commands_total", {"result": "applied"}
            )
            or 0
        )

    wait_until(lambda: applied() == 1, 5, "command applied")
    clock["t"] += 30 * 60  # half an hour at 5 kW
    sim.advance()
    assert abs(sim.device.state.charge_kwh - 2.5) < 1e-9
    clock["t"] += 60 * 60  # crosses the hour end: 27 min charging, then idle
    sim.advance()
    assert abs(sim.device.state.charge_kwh - 2.5 - 5 * 27 / 60) < 1e-9
    assert sim.device.state.mode.wire_name == "idle"
    sim.publish_state()
    wait_until(lambda: subscriber.last(topics.state) is not None, 5, "state")
    state = parse_state(subscriber.last(topics.state) or b"")
    assert abs(state.charge_kwh - sim.device.state.charge_kwh) < 1e-12
    subscriber.publish(topics.command, command.to_json())  # same id again
    wait_until(
        lambda: (
            (
                sim.metrics.registry.get_sample_value(
                    "rtp_battery_sim_commands_total", {"result": "rejected_other_hour"}
                )
                or 0
            )
            >= 1
        ),
        5,
        "replayed command refused",
    )
    sim.client.disconnect()
    sim.client.loop_stop()
