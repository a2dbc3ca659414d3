"""Historic-year replay: the outside world for the real controller, in lockstep.

For each simulated hour h the replay
1. publishes the battery state (as of h), then sets the simulated clock to h + 2 min and
   publishes it on `…/sim/clock` — from one MQTT client, so the controller always sees the
   state before the time. The ComEd-compatible API on 127.0.0.1 reveals prints up to that
   instant only: hour h-1 is complete, hour h is the future. Given a 5-minute file it serves
   those real prints (the hours are then their means), else twelve equal prints per hour;
2. waits for the hour's command; if none came — the controller acknowledged the clock message
   on `…/sim/ack` without one (prices incomplete: "pending"), or a bounded wait ran out — it
   moves the clock to h + 14 min, the controller's decide-by, exactly as the wall-clock
   scheduler would retry, and waits (bounded) again;
3. applies the command with the core battery model — or idles, recording the hour as missed —
   and books the reward; once the next hour's clock is out (while the controller ticks) it
   appends the ledger row (flushed), then saves the battery state with its cursor atomically,
   so a killed replay resumes at the interrupted hour (`--state-dir`);
4. advances.

For a `5min` profile the replay steps 5-minute slots the same way: the clock at each slot's
decision delay, then its decide-by (`schedule.decision_delay_s`, `slot_decide_by_s`); the API
reveals each print `comed.publication_delay_s` after its interval ends (core/slots.py's one
timing model); the core slot battery applies the slot's command; each slot is billed at its
hour's mean, and its row marks the stored energy at that mean.

At the end it writes the step-by-step ledger (CSV) and a summary (JSON): profit, the
perfect-foresight optimum, % of optimum, hours, missed hours (and slots, missed slots).
"""

from __future__ import annotations

import contextlib
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

import paho.mqtt.client as mqtt
from tqdm import tqdm

from controller.core import battery
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.intra_hour import slot_prices
from controller.core.optimum import perfect_foresight
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.prints import IntervalStamp, PricePoint
from controller.core.profiles import Profile, get_profile, with_reserve
from controller.core.slots import DEFAULT_TIMING, SLOT_S, SlotBattery, SlotTiming
from controller.core.timestamps import (
    FIVE_MINUTES_S,
    HOUR_S,
    floor_hour,
    format_iso_utc,
    parse_iso_utc,
)
from controller.price_files import atomic_write_text
from controller.settings import ControllerSettings, MqttSettings
from controller.wire.messages import BatteryCommand, PayloadError, iso_utc, parse_sim_clock
from controller.wire.topics import Topics, make_client
from simulator.world.battery_device import BatteryDevice
from simulator.world.comed_api import ComedApiServer, Fault, FaultHook
from simulator.world.replay_ledger import HourRecord, LedgerFile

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


def served_prints(config: ReplayConfig) -> list[PricePoint]:
    """What the replay's ComEd API serves: the real prints when it has them (stamped as the
    controller's `interval_stamp` expects), else twelve equal prints per hour."""
    if config.prints is None:
        return prints_for_hours(config.series, config.interval_stamp)
    shift_ms = FIVE_MINUTES_S * 1000 if config.interval_stamp == "start" else 0
    return [
        PricePoint(p.millis_utc - shift_ms, p.price_cents_per_kwh) for p in config.prints.points()
    ]


def clock_payload(now_utc: float, day_ahead_until_utc: int | None = None) -> bytes:
    """`…/sim/clock` payload; with the end of the replayed day-ahead series, when there is one."""
    data = {"schema": CLOCK_SCHEMA, "now_utc": iso_utc(datetime.fromtimestamp(now_utc, UTC))}
    if day_ahead_until_utc is not None:
        data["day_ahead_until_utc"] = iso_utc(datetime.fromtimestamp(day_ahead_until_utc, UTC))
    return json.dumps(data).encode()


class FeedFaults(Protocol):
    """The injection point for price-feed faults: the world never imports the fault schedule.

    `fault_for` answers, for a request during decided hour `offset`, the misbehaving answer to
    serve instead (None: answer normally). `answer` is the honest answer, `first_attempt_utc`
    maps a decided-hour offset to the simulated time of its first attempt.
    """

    def fault_for(
        self,
        offset: int,
        params: dict[str, str],
        answer: Callable[[dict[str, str], float | None], tuple[int, str]],
        now_utc: float,
        first_attempt_utc: Callable[[int], float],
    ) -> Fault | None:
        """The fault to serve, if any."""
        ...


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
    attempt_offsets_s: tuple[int, ...] = (120, 840)
    """Simulated clock messages per hour: HH:02, then HH:14 (the controller's decide-by)."""
    attempt_wait_s: float = 2.0
    """Real seconds to wait at most after an attempt that is not the last; the controller's
    `…/sim/ack` for it (its tick is over, no command: pending) ends the wait at once."""
    interval_stamp: IntervalStamp = "end"
    progress: bool = True
    client_id: str = "rtp-battery-replay"
    faults: FeedFaults | None = None
    """Price-feed faults to serve (simulator/faults plugs in here; process faults are the fault
    harness's job)."""
    day_ahead: HourlyPriceSeries | None = None
    """Day-ahead prices to serve on `rrtp/ServletFeed` (needed by day-ahead profiles)."""
    prints: PrintSeries | None = None
    """Real 5-minute prints to serve (a 5-minute `--prices` file); `series` is then their
    hourly means. Without them the API serves twelve equal prints per hour of `series`."""
    timing: SlotTiming = DEFAULT_TIMING
    """The `5min` cadence's timing model (the controller's settings): the API reveals each
    print `publication_delay_s` after its interval ends, and each slot's clock attempts start
    `decision_delay_s` after the slot starts."""
    slot_decide_by_s: int = 150
    """The controller's `schedule.slot_decide_by_s`: the slot's last clock attempt."""

    @property
    def slot_mode(self) -> bool:
        """True when the controller's profile decides 5-minute slots: the replay then steps
        slots in lockstep, not hours."""
        return self.profile.cadence == "5min"

    def step_attempts_s(self) -> tuple[int, ...]:
        """Offsets from a step's start of its simulated clock messages."""
        if self.slot_mode:
            return (self.timing.decision_delay_s, self.slot_decide_by_s)
        return self.attempt_offsets_s


def replay_config(
    settings: ControllerSettings,
    series: HourlyPriceSeries,
    first_index: int,
    last_index: int,
    ledger_path: Path,
    **options: Any,
) -> ReplayConfig:
    """A replay on the controller's own settings (same broker, credentials, site, profile)."""
    return ReplayConfig(
        series=series,
        profile=with_reserve(
            get_profile(settings.policy.resolved_profile()), settings.battery.reserve_percent
        ),
        timing=SlotTiming(settings.comed.publication_delay_s, settings.schedule.decision_delay_s),
        slot_decide_by_s=settings.schedule.slot_decide_by_s,
        mqtt=settings.mqtt,
        topic_prefix=settings.topic_prefix,
        first_index=first_index,
        last_index=last_index,
        ledger_path=ledger_path,
        client_id=f"rtp-battery-replay-{settings.site_id}",
        **options,
    )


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
    slots: int | None = None
    """5-minute cadence: slots stepped (None: an hourly replay)."""
    missed_slots: int | None = None

    def as_dict(self) -> dict[str, Any]:
        """Summary JSON."""
        slots = {"slots": self.slots, "missed_slots": self.missed_slots}
        return {
            **(slots if self.slots is not None else {}),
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
        self.api: ComedApiServer = ComedApiServer(
            served_prints(config),
            now_utc=lambda: self.sim_now_utc,
            host=config.http_host,
            port=config.http_port,
            day_ahead=config.day_ahead,
            interval_stamp=config.interval_stamp,
            publication_delay_s=config.timing.publication_delay_s if config.slot_mode else 0.0,
        )
        if config.profile.observation.needs_day_ahead and config.day_ahead is None:
            raise ValueError(
                f"profile {config.profile.name!r} observes day-ahead prices: give the replay "
                "the day-ahead series (--day-ahead FILE; for a day-ahead-priced series, the "
                "same file as --prices)"
            )
        if config.faults is not None:
            self.api.fault = self._fault_hook(config.faults)
        self.device = BatteryDevice(config.profile.battery, config.state_dir)
        self.slot_battery = SlotBattery(config.profile.battery)
        self._unsaved: HourRecord | None = None
        """The step applied in memory whose ledger row and battery state are not saved yet."""
        self.ledger = LedgerFile(config.ledger_path)
        self.current_index = config.first_index
        self._commands: queue.Queue[tuple[str, bytes]] = queue.Queue()
        self._connected = threading.Event()
        self.client = make_client(config.mqtt, config.client_id, self.topics.battery_availability)
        self.client.on_connect = self._on_connect
        self.client.on_disconnect = lambda *args: self._connected.clear()
        self.client.on_message = self._on_message
        self.controller_online = threading.Event()
        self.rejected: dict[str, int] = {}

    def _fault_hook(self, faults: FeedFaults) -> FaultHook:
        def first_attempt_utc(offset: int) -> float:
            """The decided hour's first clock attempt (its first slot's, at 5 minutes)."""
            c = self.config
            return float(c.series.hour_start_utc(c.first_index + offset) + c.step_attempts_s()[0])

        def hook(params: dict[str, str]) -> Fault | None:
            offset = self.current_index - self.config.first_index
            return faults.fault_for(
                offset, params, self.api.answer, self.sim_now_utc, first_attempt_utc
            )

        return hook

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
        client.subscribe(self.topics.sim_ack, qos=1)
        client.subscribe(self.topics.controller_availability, qos=1)
        self._connected.set()

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        if message.topic == self.topics.controller_availability:
            if message.payload == b"online":
                self.controller_online.set()
            else:
                self.controller_online.clear()
            return
        self._commands.put((message.topic, bytes(message.payload)))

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
        """Mark the battery offline, clear the retained simulated clock, and shut down.

        The clock is retained so that a restarted controller learns the simulated now; left
        on the broker after the replay, it would drive the next `clock = "mqtt"` controller
        at once to a time nobody replays."""
        cleared = self.client.publish(self.topics.sim_clock, b"", qos=1, retain=True)
        info = self.client.publish(self.topics.battery_availability, "offline", qos=1, retain=True)
        with contextlib.suppress(RuntimeError, ValueError):
            cleared.wait_for_publish(3)
            info.wait_for_publish(3)
        self.client.disconnect()
        self.client.loop_stop()
        self.api.stop()

    def _publish(self, topic: str, payload: bytes) -> None:
        self.client.publish(topic, payload, qos=1, retain=True)

    def _await_command(
        self, hour_start: datetime, wait_s: float, slot_start: datetime | None = None
    ) -> BatteryCommand | None:
        """Wait up to `wait_s` for this hour's (or this slot's) valid command; None when none
        came, or the controller acknowledged this clock message without one (pending)."""
        deadline = time.monotonic() + wait_s
        while (remaining := deadline - time.monotonic()) > 0:
            try:
                topic, payload = self._commands.get(timeout=remaining)
            except queue.Empty:
                break
            if topic == self.topics.sim_ack:
                if self._acknowledges_now(payload):
                    return None
                continue
            now = datetime.fromtimestamp(self.sim_now_utc, UTC)
            outcome = self.device.check(payload, hour_start, now, slot_start)
            if outcome.result == "applied" and outcome.command is not None:
                return outcome.command
            if outcome.result != "rejected_other_hour":  # stale retained copies are normal
                log.warning("replay: command rejected (%s): %s", outcome.result, outcome.detail)
            self.rejected[outcome.result] = self.rejected.get(outcome.result, 0) + 1
        return None

    def _acknowledges_now(self, payload: bytes) -> bool:
        """Whether an `…/sim/ack` is for the clock message just sent (older ones are late
        copies of attempts that had their command)."""
        try:
            acked = parse_sim_clock(payload).now_utc.timestamp()
        except PayloadError as error:
            log.warning("replay: bad tick acknowledgement: %s", error)
            return False
        return acked == self.sim_now_utc

    def _attempts(self, step_start_utc: int, slot: bool) -> BatteryCommand | None:
        """Publish the step's state, then its clock attempts until its command comes."""
        c = self.config
        step_start = datetime.fromtimestamp(step_start_utc, UTC)
        hour_start = datetime.fromtimestamp(floor_hour(step_start_utc), UTC)
        self._publish(self.topics.state, self.device.state_message(step_start).to_json())
        offsets = c.step_attempts_s()
        until = None if c.day_ahead is None else c.day_ahead.end_utc
        for attempt, offset_s in enumerate(offsets):
            self.sim_now_utc = float(step_start_utc + offset_s)
            self._publish(self.topics.sim_clock, clock_payload(self.sim_now_utc, until))
            self._save_step()  # the previous step's writes, while the controller ticks
            last = attempt == len(offsets) - 1
            wait_s = c.hour_timeout_s if last else c.attempt_wait_s
            command = self._await_command(hour_start, wait_s, step_start if slot else None)
            if command is not None:
                return command
        return None

    def _hour(self, index: int) -> HourRecord:
        """Simulate one hour: state, clock attempts, command, battery, reward."""
        c = self.config
        prices = c.series.prices_cents_per_kwh
        hour_start_utc = c.series.hour_start_utc(index)
        self.current_index = index
        command = self._attempts(hour_start_utc, slot=False)
        before = self.device.state.charge_kwh
        result = battery.step(
            c.profile.battery,
            before,
            Action.IDLE if command is None else Action.from_wire_name(command.action),
        )
        reward = step_reward_cents(
            c.profile.battery, before, result, float(prices[index]), float(prices[index - 1])
        )
        record = _record_for(hour_start_utc, float(prices[index]), command, before, result, reward)
        self.device.apply_hour(command, hour_start_utc + HOUR_S, save=False)
        self._unsaved = record
        return record

    def _slot(self, index: int, slot: int) -> HourRecord:
        """Simulate one 5-minute slot of hour `index`: as `_hour`, on the slot battery.

        Each slot is billed at its hour's mean; its reward marks the stored energy at that mean
        (the slot that opens the hour, at the previous hour's), so the rewards of an hour's
        twelve slots sum to the hour's change of asset value, as the offline rollout books it.
        """
        c = self.config
        prices = c.series.prices_cents_per_kwh
        slot_start_utc = c.series.hour_start_utc(index) + slot * SLOT_S
        self.current_index = index
        command = self._attempts(slot_start_utc, slot=True)
        before = self.device.state.charge_kwh
        action = Action.IDLE if command is None else Action.from_wire_name(command.action)
        result = self.slot_battery.step(before, action)
        price = float(prices[index])
        mark = float(prices[index - 1]) if slot == 0 else price
        reward = step_reward_cents(c.profile.battery, before, result, price, mark)
        record = _record_for(slot_start_utc, price, command, before, result, reward, SLOT_S)
        self.device.apply_slot(command, slot_start_utc + SLOT_S, self.slot_battery, save=False)
        self._unsaved = record
        return record

    def _save_step(self) -> None:
        """Persist the step just applied: its ledger row first, then the battery state with its
        cursor (a kill between them redoes the step). Called once the next step's clock is
        out, so the controller's tick and these writes overlap; a kill before them redoes the
        step, whose command the controller then republishes (same decision_id)."""
        if self._unsaved is None:
            return
        self.ledger.append(self._unsaved)
        self.device.save()
        self._unsaved = None

    def run(self) -> ReplayResult:
        """Replay every hour (or slot) from the saved cursor (or the first); write ledger and
        summary."""
        started = time.monotonic()
        c = self.config
        step_s = SLOT_S if c.slot_mode else HOUR_S
        first_step = c.series.hour_start_utc(c.first_index)
        end_utc = c.series.hour_start_utc(c.last_index - 1) + HOUR_S
        resume_utc = first_step
        cursor = self.device.state.cursor_utc
        if cursor is not None:
            resume_utc = max(first_step, min(end_utc, cursor - (cursor - first_step) % step_s))
            log.info("replay: resuming at %s", format_iso_utc(resume_utc))
        # a fresh replay starts a fresh ledger; a resumed one redoes the interrupted step
        self.ledger.keep_before(resume_utc if cursor is not None else c.series.start_utc)
        for step_start in tqdm(
            range(resume_utc, end_utc, step_s),
            desc="replay",
            unit="slot" if c.slot_mode else "h",
            disable=not c.progress,
            mininterval=0.5,
            initial=(resume_utc - first_step) // step_s,
            total=(end_utc - first_step) // step_s,
        ):
            index = (step_start - c.series.start_utc) // HOUR_S
            if c.slot_mode:
                self._slot(index, (step_start % HOUR_S) // SLOT_S)
            else:
                self._hour(index)
        self._save_step()
        self.sim_now_utc = float(end_utc)
        self._publish(
            self.topics.state,
            self.device.state_message(datetime.fromtimestamp(end_utc, UTC)).to_json(),
        )
        return self._finish(self.ledger.rows(), time.monotonic() - started)

    def _finish(self, records: list[HourRecord], wall_s: float) -> ReplayResult:
        c = self.config
        profit_usd = sum(r.reward_cents for r in records) / 100.0
        optimum_usd = self._optimum_usd()
        hours = sorted({floor_hour(r.hour_start_utc) for r in records})
        missed = {floor_hour(r.hour_start_utc) for r in records if r.missed}
        result = ReplayResult(
            profit_usd=profit_usd,
            optimum_usd=optimum_usd,
            pct_of_optimum=100 * profit_usd / optimum_usd if optimum_usd else 0.0,
            hours=len(hours),
            missed_hours=len(missed),
            ledger=str(c.ledger_path),
            rejected=dict(self.rejected),
            wall_s=wall_s,
            ledger_rows=records,
            slots=len(records) if c.slot_mode else None,
            missed_slots=sum(r.missed for r in records) if c.slot_mode else None,
        )
        if c.summary_path is not None:
            atomic_write_text(c.summary_path, json.dumps(result.as_dict(), indent=2) + "\n")
        return result

    def _optimum_usd(self) -> float:
        """Perfect foresight over the replayed hours: hourly steps, or — at 5-minute cadence —
        the slot battery's (the exact bound of any intra-hour controller)."""
        c = self.config
        window = c.series.slice_utc(
            c.series.hour_start_utc(c.first_index - 1), c.series.hour_start_utc(c.last_index)
        )
        if not c.slot_mode:
            return perfect_foresight(window, c.profile.battery, first_index=1).value_usd
        planner = self.slot_battery.planner()
        billed = window.prices_cents_per_kwh
        return planner.solve(float(billed[0]), slot_prices(billed[1:])).value_usd


def _record_for(
    start_utc: int,
    price_cents_per_kwh: float,
    command: BatteryCommand | None,
    before_kwh: float,
    result: battery.StepResult,
    reward_cents: float,
    step_s: int = HOUR_S,
) -> HourRecord:
    """The ledger row of one step (a missed step idles)."""
    return HourRecord(
        start_utc,
        price_cents_per_kwh,
        "idle" if command is None else command.action,
        "missed" if command is None else command.reason,
        "" if command is None else command.decision_id,
        before_kwh,
        result.charge_kwh,
        result.grid_kwh,
        reward_cents,
        command is None,
        step_s,
    )


def decided_range(
    series: HourlyPriceSeries, start: str | None, end: str | None, history_hours: int
) -> tuple[int, int]:
    """Indices [first, last) of the hours to decide between ISO UTC `start` and `end`.

    A day (`2024-06-01`) means its UTC midnight; the first `history_hours` hours are the
    observation's history and are never decided. ValueError when nothing is left.
    """

    def index(text: str | None, default: int) -> int:
        if text is None:
            return default
        moment = parse_iso_utc(text if "T" in text else f"{text}T00:00:00Z")
        return max(0, min(len(series), -(-(moment - series.start_utc) // HOUR_S)))

    first = max(index(start, history_hours), history_hours)
    last = index(end, len(series))
    if last <= first:
        raise ValueError(
            f"nothing to replay: --start/--end select no hour after the first "
            f"{history_hours} (history) hours of {series.name}"
        )
    return first, last


def wait_for_controller(replay: Replay, timeout_s: float) -> None:
    """Block until the controller announces `online` (its retained availability)."""
    if not replay.controller_online.wait(timeout_s):
        raise TimeoutError(
            f"no controller online on {replay.topics.controller_availability} "
            f"after {timeout_s} s; start `rtp-battery controller run` with "
            f'clock = "mqtt" and comed.base_url = {replay.base_url} (on a broker with '
            "deploy/mosquitto.acl, run this replay as the `replay` account: another account "
            "may not read the controller's availability)"
        )
