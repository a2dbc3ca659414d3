"""The wall-clock battery on a real broker, with an injected clock."""

from datetime import UTC, datetime, timedelta
from pathlib import Path

from controller.core.battery import PAPER_BATTERY
from controller.wire.messages import BatteryCommand, parse_state
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics
from simulator.world.battery_device import BatteryDevice
from simulator.world.realtime_battery import RealtimeBattery
from tests.conftest import Broker, Subscriber, wait_until

HOUR = datetime(2025, 6, 1, 17, tzinfo=UTC)


def _battery(
    tmp_path: Path, mosquitto: Broker, topics: Topics, clock: dict[str, float]
) -> RealtimeBattery:
    """A connected wall-clock battery on the test broker, on `clock`'s time."""
    sim = RealtimeBattery(
        BatteryDevice(PAPER_BATTERY, tmp_path),
        MqttSettings(host=mosquitto.host, port=mosquitto.port),
        topics,
        "battery-test",
        clock=lambda: clock["t"],
    )
    sim.connect()
    return sim


def _commands(sim: RealtimeBattery, result: str) -> float:
    value = sim.metrics.registry.get_sample_value(
        "rtp_battery_sim_commands_total", {"result": result}
    )
    return value or 0


def test_applies_the_commanded_mode_continuously_and_idles_after_the_hour(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    clock = {"t": (HOUR + timedelta(minutes=3)).timestamp()}
    topics = Topics("rtp-battery/rt")
    sim = _battery(tmp_path, mosquitto, topics, clock)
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
        return _commands(sim, "applied")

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
    wait_until(lambda: _commands(sim, "rejected_other_hour") >= 1, 5, "replayed command refused")
    sim.client.disconnect()
    sim.client.loop_stop()


def _slot_command(slot_start: datetime, action: str) -> bytes:
    return BatteryCommand.model_validate(
        {
            "schema": 1,
            "hour_start_utc": slot_start,
            "action": action,
            "decision_id": f"rt:{slot_start:%H%M}",
            "issued_at_utc": slot_start + timedelta(seconds=30),
            "valid_until_utc": slot_start + timedelta(minutes=5),
            "reason": "policy",
            "model_id": "m",
        }
    ).to_json()


def test_a_slot_command_holds_until_the_next_slots_decision_then_expires(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    """The `5min` timing model: a slot is decided 30 s into it and the battery holds the
    previous slot's command until then — across the hour's end too — instead of idling; with
    no newer command it idles once the hold (SLOT_HOLD_S) is over."""
    from simulator.world.realtime_battery import SLOT_HOLD_S

    last_slot = HOUR + timedelta(minutes=55)
    clock = {"t": (last_slot + timedelta(seconds=30)).timestamp()}
    topics = Topics("rtp-battery/rt")
    sim = _battery(tmp_path, mosquitto, topics, clock)
    publisher = subscriber

    def applied() -> float:
        return _commands(sim, "applied")

    try:
        publisher.publish(topics.command, _slot_command(last_slot, "charge"))
        wait_until(lambda: applied() == 1, 5, "the last slot's command applied")
        next_hour = HOUR + timedelta(hours=1)
        clock["t"] = (next_hour + timedelta(seconds=30)).timestamp()  # the next decision is due
        sim.advance()
        # 4.5 min of the slot and 30 s into the next hour, all charging at 5 kW
        assert abs(sim.device.state.charge_kwh - 5 * 300 / 3600) < 1e-9
        assert sim.device.state.mode.wire_name == "charge"
        publisher.publish(topics.command, _slot_command(next_hour, "charge"))
        wait_until(lambda: applied() == 2, 5, "the next slot's command applied")
        clock["t"] = (next_hour + timedelta(minutes=5, seconds=SLOT_HOLD_S + 60)).timestamp()
        sim.advance()  # charges to its slot's end + the hold, then idles: nothing came
        charged_s = 300 + 270 + SLOT_HOLD_S
        assert abs(sim.device.state.charge_kwh - 5 * charged_s / 3600) < 1e-9
        assert sim.device.state.mode.wire_name == "idle"
    finally:
        sim.client.disconnect()
        sim.client.loop_stop()
