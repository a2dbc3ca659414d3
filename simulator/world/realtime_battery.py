"""`rtp-battery simulator battery`: the Powerwall stand-in on the wall clock.

It applies the commanded mode continuously: every `step_s` real seconds it moves
`P × dt × time_scale / 1 h` with the core model, publishes its state (retained) every
`state_every_s`, and idles whenever no valid command holds the current hour. Availability is
`online` / `offline` (last will). Metrics on its own registry, every one set from the start.

`time_scale` (simulated seconds per real second) must be finite and in (0, MAX_TIME_SCALE]:
3600 plays one simulated hour per real second, as fast as a wall-clock controller can be
watched; anything faster belongs to the lockstep replay. Whatever the scale, one `advance` costs
at most one model step — a command holds only to the end of its hour and idling moves no
energy, so the idle rest of any interval is skipped in one go — and the loop sees `stop`
(SIGTERM) within `step_s`.

A 5-minute slot's command (`valid_until` before its hour's end) is held `SLOT_HOLD_S` past its
validity, across an hour's end too: the `5min` cadence decides each slot `decision_delay_s`
(30 s) into it, and the timing model (core/slots.py) has the battery hold the previous command
until then, not idle for a tenth of every slot. A newer command ends the hold; with none (the
controller is gone), the battery idles once the hold is over.
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any
from wsgiref.simple_server import WSGIServer

import paho.mqtt.client as mqtt
from prometheus_client import CollectorRegistry, Counter, Gauge, start_http_server

from controller.core.actions import Action
from controller.core.timestamps import HOUR_S, floor_hour
from controller.errors import PortBindError
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics, make_client
from simulator.world.battery_device import RESULTS, BatteryDevice, is_slot_command
from simulator.world.comed_api import MAX_PORT

__all__ = [
    "MAX_TIME_SCALE",
    "SLOT_HOLD_S",
    "RealtimeBattery",
    "check_time_scale",
    "time_scale_argument",
]

log = logging.getLogger(__name__)
SLOT_HOLD_S = 60
"""How long a slot's command holds past its slot: the next slot's decision is due 30 s in
(`schedule.decision_delay_s`, under 60 s by validation), with its retries a minute apart."""

MAX_TIME_SCALE = 3600.0
"""Fastest simulated clock: one simulated hour per real second."""


def check_time_scale(time_scale: float) -> float:
    """`time_scale` if finite and in (0, MAX_TIME_SCALE], else ValueError saying the range.

    0 or a negative scale freezes or reverses the simulated clock, NaN/inf make every simulated
    instant invalid, and a huge scale once made one step walk billions of hours (a hang that
    ignored SIGTERM).
    """
    if not (math.isfinite(time_scale) and 0 < time_scale <= MAX_TIME_SCALE):
        raise ValueError(
            f"time scale {time_scale!r} must be a finite number of simulated seconds per real "
            f"second in (0, {MAX_TIME_SCALE:g}]; for faster runs use `rtp-battery simulator "
            "replay`, which steps in lockstep with the controller"
        )
    return float(time_scale)


def time_scale_argument(text: str) -> float:
    """argparse `type=` for `--time-scale`: the same check, as a usage error (exit 2)."""
    try:
        return check_time_scale(float(text))
    except ValueError as error:
        detail = str(error) if "time scale" in str(error) else f"{text!r} is not a number"
        raise argparse.ArgumentTypeError(detail) from None


class BatteryMetrics:
    """The simulated battery's metrics; every gauge has a value from the start (never NaN)."""

    def __init__(self, device: BatteryDevice, sim_now: Callable[[], float] = time.time) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self._sim_now = sim_now
        self._state_as_of_utc = sim_now()
        Gauge("rtp_battery_sim_charge_kwh", "Simulated battery charge", registry=r).set_function(
            lambda: device.state.charge_kwh
        )
        Gauge(
            "rtp_battery_sim_state_age_seconds",
            "Simulated seconds since the last battery state was published (since start before "
            "the first)",
            registry=r,
        ).set_function(lambda: self._sim_now() - self._state_as_of_utc)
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

    def state_published(self, as_of_utc: float) -> None:
        """Record the simulated instant of the state just published."""
        self._state_as_of_utc = as_of_utc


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
        self.time_scale = check_time_scale(time_scale)
        self._clock = clock
        self._wall_start = clock()
        self.metrics = BatteryMetrics(device, self.sim_now)
        self._lock = threading.Lock()
        self._applied_until = self.sim_now()
        self._mode_until = float("inf")
        """When the held command ends (its `valid_until`, the hour's end bounding an hourly
        one; a slot's plus `SLOT_HOLD_S`)."""
        self._across_hours = False
        """The held command is a slot's: its hold may run into the next hour."""
        self.client = make_client(mqtt_settings, client_id, topics.battery_availability)
        self.client.on_connect = self._on_connect
        self.client.on_message = self._on_message
        self._mqtt = mqtt_settings
        self._metrics_server: WSGIServer | None = None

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
                # settle the time before the command under the old mode first: otherwise the
                # next advance would apply the new mode from the last advance on, possibly to
                # the end of the previous hour only (a whole hour per step at high time scales)
                self._advance_locked(now.timestamp())
                self.device.accept(outcome.command)
                valid_until = outcome.command.valid_until_utc.timestamp()
                self._across_hours = is_slot_command(outcome.command)
                self._mode_until = valid_until + (SLOT_HOLD_S if self._across_hours else 0)
                log.info("battery: %s for %s", outcome.command.action, hour)
            elif outcome.result != "rejected_other_hour":
                log.warning("battery: command rejected (%s): %s", outcome.result, outcome.detail)

    def advance(self) -> None:
        """Apply the held mode from the last advance up to now, split at hour ends."""
        until = self.sim_now()
        with self._lock:
            self._advance_locked(until)

    def _advance_locked(self, until: float) -> None:
        """At most one model step, however far `until` is: the held mode up to its hour's end;
        the rest is idle, which moves no energy and is skipped in one jump (no per-hour loop)."""
        while self._applied_until < until:
            if self.device.state.mode is Action.IDLE:
                self._applied_until = until
                return
            hour_end = float(floor_hour(int(self._applied_until)) + HOUR_S)
            mode_end = self._mode_until if self._across_hours else min(hour_end, self._mode_until)
            chunk_end = min(until, mode_end, hour_end)  # the core steps within one hour
            fraction = (chunk_end - self._applied_until) / HOUR_S
            self.device.step(self.device.state.mode, fraction)
            self._applied_until = chunk_end
            if chunk_end == mode_end:
                self.device.end_hour()  # no command holds beyond its hour (or its slot's hold)

    def publish_state(self) -> None:
        """Retained `…/battery/state`."""
        as_of_utc = self.sim_now()
        state = self.device.state_message(datetime.fromtimestamp(as_of_utc, UTC))
        self.client.publish(self.topics.state, state.to_json(), qos=1, retain=True)
        self.metrics.state_published(as_of_utc)

    def serve_metrics(self, host: str, port: int) -> int:
        """Start /metrics on host:port in a daemon thread; returns the bound port (0: a free one).

        A port that cannot be bound (in use, out of range, not permitted) is a PortBindError,
        which the CLI prints as one line, not a traceback.
        """
        what = "simulated battery /metrics"
        if not 0 <= port <= MAX_PORT:
            raise PortBindError(what, host, port, f"the port must be 0..{MAX_PORT}")
        try:
            server, _thread = start_http_server(port, addr=host, registry=self.metrics.registry)
        except (OSError, OverflowError) as error:
            raise PortBindError.from_os_error(what, host, port, error) from None
        self._metrics_server = server
        return int(server.server_port)

    def stop_metrics(self) -> None:
        """Stop /metrics and free its port (the loop does this when it stops)."""
        server, self._metrics_server = self._metrics_server, None
        if server is not None:
            server.shutdown()
            server.server_close()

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
        self.stop_metrics()
