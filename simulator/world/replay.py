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

This module steps the replay; its parts say the rest: replay_config.py what is replayed,
replay_api.py the ComEd stand-in's wiring, replay_link.py the MQTT side (state and clock out,
commands and acknowledgements in), replay_result.py the books, replay_ledger.py the CSV.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from datetime import UTC, datetime

from tqdm import tqdm

from controller.core import battery
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.battery import StepResult
from controller.core.cadence import PRINT_S
from controller.core.slots import SlotBattery
from controller.core.timestamps import HOUR_S, floor_hour, format_iso_utc
from controller.wire.messages import HOME_INTERVAL_S, MAX_HOME_INTERVALS, BatteryCommand
from controller.wire.topics import Topics
from simulator.world.battery_device import BatteryDevice
from simulator.world.comed_api import ComedApiServer
from simulator.world.replay_api import comed_api_for
from simulator.world.replay_config import FeedFaults, ReplayConfig, decided_range, replay_config
from simulator.world.replay_ledger import HourRecord, LedgerFile
from simulator.world.replay_link import ReplayLink
from simulator.world.replay_result import ReplayResult, step_record, summarize

__all__ = [
    "FeedFaults",
    "Replay",
    "ReplayConfig",
    "ReplayResult",
    "decided_range",
    "replay_config",
    "wait_for_controller",
]

log = logging.getLogger(__name__)


class Replay:
    """Owns the simulated clock, the ComEd-compatible API and the battery."""

    def __init__(self, config: ReplayConfig) -> None:
        self.config = config
        self.topics = Topics(config.topic_prefix)
        self.sim_now_utc = float(config.series.hour_start_utc(config.first_index))
        self.current_index = config.first_index
        self.api: ComedApiServer = comed_api_for(
            config,
            now_utc=lambda: self.sim_now_utc,
            decided_offset=lambda: self.current_index - config.first_index,
        )
        self.device = BatteryDevice(config.profile.battery, config.state_dir)
        self.slot_battery = SlotBattery(config.profile.battery, config.profile.cadence)
        """The step battery of the controller's cadence (core/slots.py)."""
        self.home_battery = config.home_battery
        """The battery behind the meter when the replay has a home (core/home.py)."""
        self._unsaved: HourRecord | None = None
        """The step applied in memory whose ledger row and battery state are not saved yet."""
        self.ledger = LedgerFile(config.ledger_path)
        self.link = ReplayLink(config.mqtt, config.client_id, self.topics)
        self.controller_online = self.link.controller_online
        self.rejected: dict[str, int] = {}

    @property
    def base_url(self) -> str:
        """Where the controller's `comed.base_url` must point."""
        return self.api.base_url

    def start(self, connect_timeout_s: float = 30.0) -> None:
        """Serve the API and connect to the broker."""
        self.api.start()
        self.link.connect(connect_timeout_s)

    def stop(self) -> None:
        """Mark the battery offline, clear the retained simulated clock (replay_link.py says
        why), and shut down."""
        self.link.close()
        self.api.stop()

    def _await_command(
        self, hour_start: datetime, wait_s: float, slot_start: datetime | None = None
    ) -> BatteryCommand | None:
        """Wait up to `wait_s` for this hour's (or this slot's) valid command; None when none
        came, or the controller acknowledged this clock message without one (pending)."""
        for payload in self.link.commands(wait_s, self.sim_now_utc):
            now = datetime.fromtimestamp(self.sim_now_utc, UTC)
            outcome = self.device.check(payload, hour_start, now, slot_start)
            if outcome.result == "applied" and outcome.command is not None:
                return outcome.command
            if outcome.result != "rejected_other_hour":  # stale retained copies are normal
                log.warning("replay: command rejected (%s): %s", outcome.result, outcome.detail)
            self.rejected[outcome.result] = self.rejected.get(outcome.result, 0) + 1
        return None

    def _attempts(self, step_start_utc: int, slot: bool) -> BatteryCommand | None:
        """Publish the step's state, then its clock attempts until its command comes."""
        c = self.config
        step_start = datetime.fromtimestamp(step_start_utc, UTC)
        hour_start = datetime.fromtimestamp(floor_hour(step_start_utc), UTC)
        state = self.device.state_message(step_start, self._home_intervals(step_start_utc))
        self.link.publish_state(state.to_json())
        offsets = c.step_attempts_s()
        until = None if c.day_ahead is None else c.day_ahead.end_utc
        for attempt, offset_s in enumerate(offsets):
            self.sim_now_utc = float(step_start_utc + offset_s)
            self.link.publish_clock(self.sim_now_utc, until)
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
        record = step_record(hour_start_utc, float(prices[index]), command, before, result, reward)
        self.device.apply_hour(command, hour_start_utc + HOUR_S, save=False)
        self._unsaved = record
        return record

    def _slot(self, index: int, position: int) -> HourRecord:
        """Simulate the step at print position `position` of hour `index` (core/cadence.py: a
        5-minute slot's index, 0/3/6/9 for 15 minutes): as `_hour`, on the step battery.

        Each step is billed at its hour's mean; its reward marks the stored energy at that mean
        (the step that opens the hour, at the previous hour's), so the rewards of an hour's
        steps sum to the hour's change of asset value, as the offline rollout books it.
        """
        c = self.config
        step_s = c.profile.cadence.step_s
        prices = c.series.prices_cents_per_kwh
        slot_start_utc = c.series.hour_start_utc(index) + position * PRINT_S
        self.current_index = index
        command = self._attempts(slot_start_utc, slot=True)
        before = self.device.state.charge_kwh
        action = Action.IDLE if command is None else Action.from_wire_name(command.action)
        step = self._step_of(slot_start_utc)
        result = step(before, action)
        price = float(prices[index])
        mark = float(prices[index - 1]) if position == 0 else price
        reward = step_reward_cents(c.profile.battery, before, result, price, mark)
        record = step_record(slot_start_utc, price, command, before, result, reward, step_s)
        self.device.apply_slot(command, slot_start_utc + step_s, step, save=False)
        self._unsaved = record
        return record

    def _step_of(self, slot_start_utc: int) -> Callable[[float, Action], StepResult]:
        """How the battery moves in this step: the slot battery, or behind the meter the home
        battery on the step's net load."""
        home, load = self.home_battery, self.config.home_load
        if home is None or load is None:
            return self.slot_battery.step
        step_s = self.config.profile.cadence.step_s
        net_kwh = float(load.net_kwh(slot_start_utc, 1, step_s)[0])
        return lambda charge, action: home.step(charge, action, net_kwh)

    def _home_intervals(self, as_of_utc: int) -> list[dict[str, object]] | None:
        """The home's metered 5-minute intervals of the last two hours (as far as the load
        covers them), for the battery state."""
        load = self.config.home_load
        if load is None:
            return None
        first = max(load.start_utc, as_of_utc - MAX_HOME_INTERVALS * HOME_INTERVAL_S)
        n = max(0, (min(as_of_utc, load.end_utc) - first) // HOME_INTERVAL_S)
        loads, pvs = load.energy_kwh(first, n, HOME_INTERVAL_S)
        return [
            {
                "interval_end_utc": format_iso_utc(first + (k + 1) * HOME_INTERVAL_S),
                "load_kwh": float(loads[k]),
                "pv_kwh": float(pvs[k]),
            }
            for k in range(n)
        ]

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
        step_s = c.profile.cadence.step_s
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
                self._slot(index, c.profile.cadence.print_position(step_start))
            else:
                self._hour(index)
        self._save_step()
        self.sim_now_utc = float(end_utc)
        end = datetime.fromtimestamp(end_utc, UTC)
        self.link.publish_state(self.device.state_message(end).to_json())
        wall_s = time.monotonic() - started
        return summarize(c, self.ledger.rows(), self.slot_battery, self.rejected, wall_s)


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
