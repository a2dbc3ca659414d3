"""The simulated Powerwall: validates commands and applies them with the core battery model.

It never has a battery model of its own: every energy move is `controller.core.battery.step`
(for a fraction of an hour, with the per-hour energy scaled by that fraction). A command is
applied only if it parses, is for the hour being simulated, has not expired and carries a
`decision_id` not applied before; anything else is rejected with a result label (counted in
metrics) and changes nothing. Charge and the applied ids persist across restarts (atomic JSON
write under the state directory).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime, timedelta
from functools import partial
from pathlib import Path

from controller.core import battery
from controller.core.actions import Action
from controller.core.battery import BatterySpec, StepResult
from controller.price_files import atomic_write_text
from controller.wire.messages import BatteryCommand, BatteryState, PayloadError, parse_command

__all__ = ["RESULTS", "BatteryDevice", "is_slot_command"]

log = logging.getLogger(__name__)
STATE_FILE = "battery_state.json"
MAX_REMEMBERED_IDS = 48  # commands for other hours (slots) are refused anyway

RESULTS = (
    "applied",
    "rejected_payload",
    "rejected_expired",
    "rejected_other_hour",
    "rejected_duplicate",
)


@dataclass
class DeviceState:
    """What persists across restarts."""

    charge_kwh: float
    applied_ids: list[str] = field(default_factory=list)
    mode: Action = Action.IDLE
    cursor_utc: int | None = None  # replay: start of the next hour to simulate


@dataclass(frozen=True)
class CommandOutcome:
    """Result of offering a payload to the battery."""

    result: str
    command: BatteryCommand | None = None
    detail: str = ""


def is_slot_command(command: BatteryCommand) -> bool:
    """A 5-minute slot's command: valid for less than an hour from its start."""
    return command.valid_until_utc - command.hour_start_utc < timedelta(hours=1)


class BatteryDevice:
    """A battery with persistent charge; the caller (replay or real-time loop) owns the clock."""

    def __init__(self, spec: BatterySpec, state_dir: Path | None) -> None:
        self.spec = spec
        self.path = None if state_dir is None else state_dir / STATE_FILE
        self.state = self._load()
        self.energy_charged_kwh = 0.0
        self.energy_discharged_kwh = 0.0

    def _load(self) -> DeviceState:
        if self.path is None or not self.path.is_file():
            return DeviceState(self.spec.initial_charge_kwh)
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
            charge = float(data["charge_kwh"])
            if not 0 <= charge <= self.spec.capacity_kwh:
                raise ValueError(f"charge {charge} outside 0..{self.spec.capacity_kwh}")
            cursor = data.get("cursor_utc")
            return DeviceState(
                charge,
                [str(i) for i in data["applied_ids"]],
                Action.from_wire_name(data.get("mode", "idle")),
                None if cursor is None else int(cursor),
            )
        except (OSError, ValueError, KeyError, TypeError) as error:
            raise ValueError(
                f"battery state file {self.path} is unreadable ({error}); move it "
                "away to start from the initial charge"
            ) from None

    def save(self) -> None:
        """Persist charge, applied ids and cursor in one atomic write."""
        if self.path is None:
            return
        ids = self.state.applied_ids[-MAX_REMEMBERED_IDS:]
        atomic_write_text(
            self.path,
            json.dumps(
                {
                    "charge_kwh": self.state.charge_kwh,
                    "applied_ids": ids,
                    "mode": self.state.mode.wire_name,
                    "cursor_utc": self.state.cursor_utc,
                }
            ),
        )

    def check(
        self,
        payload: bytes,
        hour_start_utc: datetime,
        now_utc: datetime,
        slot_start_utc: datetime | None = None,
    ) -> CommandOutcome:
        """Validate a command payload for the hour starting at `hour_start_utc`.

        An hourly command must be for that hour; a 5-minute slot's command (`valid_until` less
        than an hour after its start) for a slot of that hour, not yet over — and, when the
        caller steps slots in lockstep (`slot_start_utc`), for exactly that slot.
        """
        try:
            command = parse_command(payload)
        except PayloadError as error:
            return CommandOutcome("rejected_payload", None, str(error))
        start = command.hour_start_utc
        slot_command = is_slot_command(command)
        command_hour = start.replace(minute=0, second=0, microsecond=0) if slot_command else start
        wanted = hour_start_utc if slot_start_utc is None else slot_start_utc
        if (command_hour if slot_start_utc is None else start) != wanted:
            return CommandOutcome(
                "rejected_other_hour",
                command,
                f"command for {command.hour_start_utc}, expected {wanted}",
            )
        if command.valid_until_utc <= now_utc:
            return CommandOutcome(
                "rejected_expired", command, f"valid until {command.valid_until_utc}, now {now_utc}"
            )
        if command.decision_id in self.state.applied_ids:
            return CommandOutcome(
                "rejected_duplicate", command, f"{command.decision_id} was applied already"
            )
        return CommandOutcome("applied", command)

    def accept(self, command: BatteryCommand) -> None:
        """Remember a checked command as applied (its mode holds until the hour ends)."""
        self.state.applied_ids.append(command.decision_id)
        self.state.mode = Action.from_wire_name(command.action)
        self.save()

    def step(self, action: Action, fraction_of_hour: float = 1.0) -> StepResult:
        """Move energy for `fraction_of_hour` hours with the core model; persist."""
        spec = (
            self.spec
            if fraction_of_hour == 1.0
            else replace(
                self.spec,
                max_energy_per_hour_kwh=self.spec.max_energy_per_hour_kwh * fraction_of_hour,
            )
        )
        before = self.state.charge_kwh
        result = battery.step(spec, before, action)
        self.state.charge_kwh = result.charge_kwh
        self.energy_charged_kwh += max(0.0, result.charge_kwh - before)
        self.energy_discharged_kwh += result.discharged_kwh
        self.save()
        return result

    def end_hour(self) -> None:
        """No command holds beyond its hour."""
        self.state.mode = Action.IDLE

    def apply_hour(
        self, command: BatteryCommand | None, next_cursor_utc: int, save: bool = True
    ) -> StepResult:
        """Lockstep: a whole hour under `command` (idle without one), then the cursor moves.

        One atomic save records the charge, the applied id and the cursor together, so a kill
        at any point either redoes the hour from scratch or has finished it — never applies a
        command twice and never loses one. `save=False` leaves that save to the caller (the
        replay saves once the next step's clock is out).
        """
        return self._apply(command, next_cursor_utc, partial(battery.step, self.spec), save)

    def apply_slot(
        self,
        command: BatteryCommand | None,
        next_cursor_utc: int,
        step: Callable[[float, Action], StepResult],
        save: bool = True,
    ) -> StepResult:
        """Lockstep at 5 minutes: one slot under `command` with the core's step (the slot
        battery's: exact 1/12 kWh units for the paper battery; or the home battery's on the
        slot's net load), saved with the cursor as `apply_hour` is."""
        return self._apply(command, next_cursor_utc, step, save)

    def _apply(
        self,
        command: BatteryCommand | None,
        next_cursor_utc: int,
        step: Callable[[float, Action], StepResult],
        save: bool,
    ) -> StepResult:
        action = Action.IDLE if command is None else Action.from_wire_name(command.action)
        before = self.state.charge_kwh
        result = step(before, action)
        self.state.charge_kwh = result.charge_kwh
        self.energy_charged_kwh += max(0.0, result.charge_kwh - before)
        self.energy_discharged_kwh += result.discharged_kwh
        if command is not None:
            self.state.applied_ids.append(command.decision_id)
        self.state.mode = Action.IDLE
        self.state.cursor_utc = next_cursor_utc
        if save:
            self.save()
        return result

    def state_message(
        self, as_of_utc: datetime, home_intervals: list[dict[str, object]] | None = None
    ) -> BatteryState:
        """The `…/battery/state` payload (with the home's last metered intervals, if any)."""
        return BatteryState.model_validate(
            {
                "home_intervals": home_intervals or [],
                "schema": 1,
                "charge_kwh": self.state.charge_kwh,
                "capacity_kwh": self.spec.capacity_kwh,
                "max_energy_per_hour_kwh": self.spec.max_energy_per_hour_kwh,
                "mode": self.state.mode.wire_name,
                "applied_decision_id": self.state.applied_ids[-1]
                if self.state.applied_ids
                else None,
                "as_of_utc": as_of_utc.astimezone(UTC),
            }
        )
