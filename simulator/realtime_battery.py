"""`rtp-battery simulator battery`: the Powerwall stand-in on the wall clock.

It applies the commanded mode continuously: every `step_s` real seconds it moves
`P × dt × time_scale / 1 h` with the core model, publishes its state (retained) every
`state_every_s`, and idles whenever no valid command holds the current hour. Availability is
`online` / `offline` (last will). Metrics on its own registry.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

import paho.mqtt.client as mqtt
from prometheus_client import CollectorRegistry, Counter, Gauge

from controller.adapters.mqtt_client import Topics, make_client
from controller.core.timestamps import HOUR_S, floor_hour
from controller.settings import MqttSettings
from simulator.battery_device import RESULTS, BatteryDevice

log = logging.getLogger(__name__)


class BatteryMetrics:
    """The simulated battery's metrics."""

    def __init__(self, device: BatteryDevice) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        Gauge("rtp_battery_sim_charge_kwh", "Simulated battery charge", registry=r).set_function(
            lambda: device.state.charge_kwh
        )
        self.commands = Counter(
            "rtp_battery_sim_commands", "Commands by result", ["result"], registry=r
        )
        for result in RESULTS:
            self.commands.labels(result)
        Gauge(
            "rtp_battery_sim_energy_charged_kwh", "Energy stored since start", registry=r
        ).set_function(lambda: device.energy_charged_kwh)
        Gauge(
            "rtp_battery_sim_energy_discharged_kwh",
            "Energy taken from the store since start",
            registry=r,
        ).set_function(lambda: device.energy_discharged_kwh)


class RealtimeBattery:
    """Wall-clock (optionally time-scaled) battery on MQTT."""

    def __init__(
        self,
        device: BatteryDevice,
        mqtt_settings: MqttSettings,
        topics: Topics,
        client_id: str,
        time_scale: float = 1.0,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.device = device
        self.topics = topics
        self.time_scale = time_scale
        self._clock = clock
        self._wall_start = clock()
        self.metrics = BatteryMetrics(device)
        self._lock = threading.Lock()
        self._applied_until = self.sim_now()
        self.client = make_client(mqtt_settings, client_id, topics.battery_availability)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self._mqtt = mqtt_settings

    def sim_now(self) -> float:
        """Simulated now: wall time, sped up by `time_scale` from the start."""
        wall = self._clock()
        return self._wall_start + (wall - self._wall_start) * self.time_scale

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            log.error("battery: broker refused the connection: %s", reason_code)
            return
        client.publish(self.topics.battery_availability, "online", qos=1, retain=True)
        client.subscribe(self.topics.command, qos=1)

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        now = datetime.fromtimestamp(self.sim_now(), UTC)
        hour = datetime.fromtimestamp(floor_hour(int(now.timestamp())), UTC)
        with self._lock:
            outcome = self.device.check(bytes(message.payload), hour, now)
            self.metrics.commands.labels(outcome.result).inc()
            if outcome.result == "applied" and outcome.command is not None:
                self.device.accept(outcome.command)
                log.info("battery: %s for %s", outcome.command.action, hour)
            elif outcome.result != "rejected_other_hour":
                log.warning("battery: command rejected (%s): %s", outcome.result, outcome.detail)

    def advance(self) -> None:
        """Apply the held mode from the last advance up to now, split at hour ends."""
        until = self.sim_now()
        with self._lock:
            while self._applied_until < until:
                hour_end = floor_hour(int(self._applied_until)) + HOUR_S
                chunk_end = min(until, float(hour_end))
                fraction = (chunk_end - self._applied_until) / HOUR_S
                self.device.step(self.device.state.mode, fraction)
                self._applied_until = chunk_end
                if chunk_end == hour_end:
                    self.device.end_hour()  # no command holds beyond its hour

    def publish_state(self) -> None:
        """Retained `…/battery/state`."""
        state = self.device.state_message(datetime.fromtimestamp(self.sim_now(), UTC))
        self.client.publish(self.topics.state, state.to_json(), qos=1, retain=True)

    def connect(self) -> None:
        """Connect in the background (paho retries until the broker is there)."""
        self.client.connect_async(self._mqtt.host, self._mqtt.port)
        self.client.loop_start()

    def run(self, stop: threading.Event, step_s: float = 1.0, state_every_s: float = 10.0) -> None:
        """Loop until `stop`."""
        self.connect()
        last_state = 0.0
        while not stop.wait(step_s):
            self.advance()
            now = self._clock()
            if now - last_state >= state_every_s:
                self.publish_state()
                last_state = now
        self.publish_state()
        self.client.publish(self.topics.battery_availability, "offline", qos=1, retain=True)
        self.client.disconnect()
        self.client.loop_stop()
