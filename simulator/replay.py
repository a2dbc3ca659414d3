"""Historic-year replay: the outside world for the real controller, in lockstep.

For each simulated hour h the replay
1. sets the simulated clock to h + `tick_offset_s` (the ComEd-compatible API on 127.0.0.1
   then reveals prints up to that instant only — hour h-1 is complete, hour h is the future);
2. publishes the battery state (as of h) and then the clock on `…/sim/clock`, from one MQTT
   client, so the controller always sees the state before the time;
3. waits (real seconds, bounded) for a valid command for hour h, applies it with the core
   battery model — or idles, recording the hour as missed — and books the reward;
4. advances.

At the end it writes the hour-by-hour ledger (CSV) and a summary (JSON): profit, the
perfect-foresight optimum, % of optimum, hours, missed hours.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
from tqdm import tqdm

from controller.adapters.mqtt_client import Topics, make_client
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.comed_feed import IntervalStamp, PricePoint
from controller.core.optimum import perfect_foresight
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import Profile
from controller.core.timestamps import FIVE_MINUTES_S, HOUR_S, format_iso_utc
from controller.messages import iso_utc
from controller.price_files import atomic_write_text
from controller.settings import MqttSettings
from simulator.battery_device import BatteryDevice
from simulator.comed_api import ComedApiServer

log = logging.getLogger(__name__)
CLOCK_SCHEMA = 1


def prints_for_hours(
    series: HourlyPriceSeries, interval_stamp: IntervalStamp = "end"
) -> list[PricePoint]:
    """Twelve equal 5-minute prints per hour whose mean is exactly the hourly price."""
    offset_s = FIVE_MINUTES_S if interval_stamp == "end" else 0
    points: list[PricePoint] = []
    for index in range(len(series)):
        price = float(series.prices_cents_per_kwh[index])
        start = series.hour_start_utc(index)
        points.extend(
            PricePoint((start + offset_s + k * FIVE_MINUTES_S) * 1000, price) for k in range(12)
        )
    return points


def clock_payload(now_utc: float) -> bytes:
    """`…/sim/clock` payload."""
    return json.dumps(
        {"schema": CLOCK_SCHEMA, "now_utc": iso_utc(datetime.fromtimestamp(now_utc, UTC))}
    ).encode()


@dataclass
class ReplayConfig:
    """What to replay and where the controller finds it."""

    series: HourlyPriceSeries
    profile: Profile
    mqtt: MqttSettings
    topic_prefix: str
    first_index: int
    last_index: int
    ledger_path: Path
    summary_path: Path | None = None
    state_dir: Path | None = None
    http_host: str = "127.0.0.1"
    http_port: int = 0
    hour_timeout_s: float = 10.0
    tick_offset_s: int = 120
    interval_stamp: IntervalStamp = "end"
    progress: bool = True
    client_id: str = "rtp-battery-replay"


@dataclass
class HourRecord:
    """One row of the replay ledger."""

    hour_start_utc: str
    price_cents_per_kwh: float
    action: str
    reason: str
    decision_id: str
    charge_before_kwh: float
    charge_after_kwh: float
    grid_kwh: float
    reward_cents: float
    missed: bool


@dataclass
class ReplayResult:
    """Summary of a replay."""

    profit_usd: float
    optimum_usd: float
    pct_of_optimum: float
    hours: int
    missed_hours: int
    ledger: str
    rejected: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    ledger_rows: list[HourRecord] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Summary JSON."""
        return {
            "profit_usd": self.profit_usd,
            "optimum_usd": self.optimum_usd,
            "pct_of_optimum": self.pct_of_optimum,
            "hours": self.hours,
            "missed_hours": self.missed_hours,
            "ledger": self.ledger,
            "rejected_commands": self.rejected,
            "wall_s": self.wall_s,
        }


class Replay:
    """Owns the simulated clock, the ComEd-compatible API and the battery."""

    def __init__(self, config: ReplayConfig) -> None:
        self.config = config
        self.topics = Topics(config.topic_prefix)
        self.sim_now_utc = float(config.series.hour_start_utc(config.first_index))
        self.api = ComedApiServer(
            prints_for_hours(config.series, config.interval_stamp),
            now_utc=lambda: self.sim_now_utc,
            host=config.http_host,
            port=config.http_port,
        )
        self.device = BatteryDevice(config.profile.battery, config.state_dir)
        self._commands: queue.Queue[bytes] = queue.Queue()
        self._connected = threading.Event()
        self.client = make_client(config.mqtt, config.client_id, self.topics.battery_availability)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = lambda *args: self._connected.clear()
        self.client.on_message = self._on_message
        self.controller_online = threading.Event()
        self.rejected: dict[str, int] = {}

    @property
    def base_url(self) -> str:
        """Where the controller's `comed.base_url` must point."""
        return self.api.base_url

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            log.error("replay: broker refused the connection: %s", reason_code)
            return
        client.publish(self.topics.battery_availability, "online", qos=1, retain=True)
        client.subscribe(self.topics.command, qos=1)
        client.subscribe(self.topics.controller_availability, qos=1)
        self._connected.set()

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        if message.topic == self.topics.controller_availability:
            if message.payload == b"online":
                self.controller_online.set()
            else:
                self.controller_online.clear()
            return
        self._commands.put(bytes(message.payload))

    def start(self, connect_timeout_s: float = 30.0) -> None:
        """Serve the API and connect to the broker."""
        self.api.start()
        self.client.connect_async(self.config.mqtt.host, self.config.mqtt.port)
        self.client.loop_start()
        if not self._connected.wait(connect_timeout_s):
            raise ConnectionError(
                f"replay: no MQTT broker at {self.config.mqtt.host}:"
                f"{self.config.mqtt.port} after {connect_timeout_s} s"
            )

    def stop(self) -> None:
        """Mark the battery offline and shut down."""
        info = self.client.publish(self.topics.battery_availability, "offline", qos=1, retain=True)
        with contextlib.suppress(RuntimeError, ValueError):
            info.wait_for_publish(3)
        self.client.disconnect()
        self.client.loop_stop()
        self.api.stop()

    def _publish(self, topic: str, payload: bytes) -> None:
        self.client.publish(topic, payload, qos=1, retain=True)

    def _await_command(self, hour_start: datetime, now: datetime) -> tuple[Action, str, str]:
        """Wait for this hour's valid command; returns (action, reason, decision_id)."""
        deadline = time.monotonic() + self.config.hour_timeout_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                payload = self._commands.get(timeout=remaining)
            except queue.Empty:
                break
            outcome = self.device.check(payload, hour_start, now)
            if outcome.result == "applied" and outcome.command is not None:
                self.device.accept(outcome.command)
                return (
                    Action.from_wire_name(outcome.command.action),
                    outcome.command.reason,
                    outcome.command.decision_id,
                )
            if outcome.result != "rejected_other_hour":  # stale retained copies are normal
                log.warning("replay: command rejected (%s): %s", outcome.result, outcome.detail)
            self.rejected[outcome.result] = self.rejected.get(outcome.result, 0) + 1
        return Action.IDLE, "missed", ""

    def run(self) -> ReplayResult:
        """Replay every hour; write ledger and summary."""
        started = time.monotonic()
        c = self.config
        prices = c.series.prices_cents_per_kwh
        records: list[HourRecord] = []
        for index in tqdm(
            range(c.first_index, c.last_index),
            desc="replay",
            unit="h",
            disable=not c.progress,
            mininterval=0.5,
        ):
            hour_start_utc = c.series.hour_start_utc(index)
            hour_start = datetime.fromtimestamp(hour_start_utc, UTC)
            self.sim_now_utc = float(hour_start_utc + c.tick_offset_s)
            now = datetime.fromtimestamp(self.sim_now_utc, UTC)
            self._publish(self.topics.state, self.device.state_message(hour_start).to_json())
            self._publish(self.topics.sim_clock, clock_payload(self.sim_now_utc))
            action, reason, decision = self._await_command(hour_start, now)
            before = self.device.state.charge_kwh
            result = self.device.step(action)
            reward = step_reward_cents(
                c.profile.battery, before, result, float(prices[index]), float(prices[index - 1])
            )
            self.device.end_hour()
            records.append(
                HourRecord(
                    format_iso_utc(hour_start_utc),
                    float(prices[index]),
                    action.wire_name,
                    reason,
                    decision,
                    before,
                    result.charge_kwh,
                    result.grid_kwh,
                    reward,
                    reason == "missed",
                )
            )
        end_utc = c.series.hour_start_utc(c.last_index - 1) + HOUR_S
        self.sim_now_utc = float(end_utc)
        self._publish(
            self.topics.state,
            self.device.state_message(datetime.fromtimestamp(end_utc, UTC)).to_json(),
        )
        return self._finish(records, time.monotonic() - started)

    def _finish(self, records: list[HourRecord], wall_s: float) -> ReplayResult:
        c = self.config
        window = c.series.slice_utc(
            c.series.hour_start_utc(c.first_index - 1), c.series.hour_start_utc(c.last_index)
        )
        optimum = perfect_foresight(window, c.profile.battery, first_index=1)
        profit_usd = sum(r.reward_cents for r in records) / 100.0
        self._write_ledger(records)
        result = ReplayResult(
            profit_usd=profit_usd,
            optimum_usd=optimum.value_usd,
            pct_of_optimum=100 * profit_usd / optimum.value_usd if optimum.value_usd else 0.0,
            hours=len(records),
            missed_hours=sum(r.missed for r in records),
            ledger=str(c.ledger_path),
            rejected=dict(self.rejected),
            wall_s=wall_s,
            ledger_rows=records,
        )
        if c.summary_path is not None:
            atomic_write_text(c.summary_path, json.dumps(result.as_dict(), indent=2) + "\n")
        return result

    def _write_ledger(self, records: list[HourRecord]) -> None:
        fields = list(HourRecord.__dataclass_fields__)
        rows = [fields] + [[getattr(r, f) for f in fields] for r in records]
        out = io.StringIO()
        csv.writer(out, lineterminator="\n").writerows(rows)
        atomic_write_text(self.config.ledger_path, out.getvalue())


def wait_for_controller(replay: Replay, timeout_s: float) -> None:
    """Block until the controller announces `online` (its retained availability)."""
    if not replay.controller_online.wait(timeout_s):
        raise TimeoutError(
            f"no controller online on {replay.topics.controller_availability} "
            f"after {timeout_s} s; start `rtp-battery controller run` with "
            f'clock = "mqtt" and comed.base_url = {replay.base_url}'
        )
