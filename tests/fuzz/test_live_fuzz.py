"""Random payloads on the real broker: the controller's state topic and the battery's command
topic. Nothing crashes, every bad payload is counted, no state changes."""

from __future__ import annotations

import json
import random
from pathlib import Path

from controller.adapters.mqtt.battery_link import MqttBatteryLink
from controller.adapters.mqtt.session import MqttSession
from controller.core.battery import PAPER_BATTERY
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics
from simulator.world.battery_device import BatteryDevice
from simulator.world.realtime_battery import RealtimeBattery
from tests.conftest import Broker, Subscriber, wait_until


def _payloads(seed: int, n: int) -> list[bytes]:
    rng = random.Random(seed)
    shapes = [
        lambda: rng.randbytes(rng.randint(0, 200)),
        lambda: json.dumps(rng.choice([None, 1, "x", [], {}, [1, 2], {"schema": 1}])).encode(),
        lambda: json.dumps(
            {
                "schema": 1,
                "charge_kwh": rng.uniform(-50, 50),
                "action": "charge",
                "capacity_kwh": rng.choice([0, 13.5, -1]),
                "mode": "boost",
            }
        ).encode(),
        lambda: b"\x00" * rng.randint(1, 5000),
    ]
    return [rng.choice(shapes)() for _ in range(n)]


def test_random_payloads_never_crash_controller_or_battery(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    topics = Topics("rtp-battery/fuzz")
    settings = MqttSettings(host=mosquitto.host, port=mosquitto.port)
    rejected = {"state": 0}
    session = MqttSession(settings, topics, "fuzz-controller")
    link = MqttBatteryLink(
        session, on_state_rejected=lambda: rejected.__setitem__("state", rejected["state"] + 1)
    )
    session.start()
    assert session.connected.wait(5)
    device = BatteryDevice(PAPER_BATTERY, tmp_path / "battery")
    sim = RealtimeBattery(device, settings, topics, "fuzz-battery")
    sim.connect()
    wait_until(lambda: subscriber.last(topics.battery_availability) == b"online", 5, "battery")
    payloads = _payloads(11, 60)
    for payload in payloads:
        subscriber.publish(topics.state, payload, retain=False)
        subscriber.publish(topics.command, payload, retain=False)

    def commands_seen() -> float:
        return sum(
            sim.metrics.registry.get_sample_value("rtp_battery_sim_commands_total", {"result": r})
            or 0
            for r in (
                "rejected_payload",
                "rejected_other_hour",
                "rejected_expired",
                "rejected_duplicate",
                "applied",
            )
        )

    wait_until(
        lambda: rejected["state"] == len(payloads) and commands_seen() == len(payloads),
        10,
        "every payload handled",
    )
    assert link.latest_state() is None and session.loop_alive()
    assert (
        sim.metrics.registry.get_sample_value(
            "rtp_battery_sim_commands_total", {"result": "applied"}
        )
        == 0
    )
    assert device.state.charge_kwh == 0 and device.state.applied_ids == []
    session.stop()
    sim.client.disconnect()
    sim.client.loop_stop()
