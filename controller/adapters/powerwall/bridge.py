"""The Powerwall bridge's rules: a battery command becomes calls on the gateway, the owner's
own mode comes back whenever no valid command holds, and the backup reserve is kept by the
bridge itself (docs/ARCHITECTURE.md, "The Powerwall bridge").

Two strategies (`powerwall.strategy`), both through pypowerwall (`gateway.py`):

- `mode` (the gateway's local API, customer password): `charge` = operation mode `backup`
  (the gateway fills the battery, from solar and — where the utility allows — the grid),
  `discharge` = `self_consumption` with the reserve at the owner's backup reserve (the battery
  covers the home's load down to it; a Powerwall in this mode does not export from the
  battery), `idle` = `self_consumption` with the reserve raised to the current charge (it
  holds what it has). No exact 5 kW in either direction: the gateway decides the power.
- `dispatch` (v1r TEDAPI, a paired RSA key): a timed battery power setpoint — `charge` −P,
  `discharge` +P, `idle` 0 W — until the command's `valid_until_utc`. The setpoint ignores the
  gateway's backup reserve, so the bridge refuses a discharge at or below the reserve and
  turns a running one to 0 W when a poll finds the charge there.

The gateway's state of charge is checked once, where it is read (`charge_percent_from`): a
reading that is not a finite number, or lies outside 0–100 % by more than
`CHARGE_TOLERANCE_PERCENT`, is no charge at all, exactly as a gateway that did not answer — no
state is published, and a discharge is refused as at an unknown charge. A NaN would otherwise
pass every comparison with the reserve and be clamped to an empty battery in the state.

On start the bridge reads the owner's mode and reserve; `release` (SIGTERM, a command that
expires with none after it, a gateway call that fails) writes them back (`mode`) or ends the
dispatch (`dispatch`), so the Powerwall is never left forced when the bridge is not driving it.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any, Literal, Protocol

from controller.adapters.powerwall.meter_reads import MeterReads
from controller.errors import RtpBatteryError
from controller.wire.messages import BatteryCommand, BatteryState, PayloadError, parse_command

__all__ = [
    "CHARGE_TOLERANCE_PERCENT",
    "HOLD_S",
    "BridgeError",
    "Gateway",
    "OwnerSetting",
    "PowerwallBridge",
    "Strategy",
]

log = logging.getLogger(__name__)
Strategy = Literal["mode", "dispatch"]
HOLD_S = 60
"""A command holds this long past its validity (the next one is due 30 s into its step)."""
MAX_DISPATCH_S = 86_400
CHARGE_TOLERANCE_PERCENT = 0.5
"""How far outside 0–100 % a gateway's reading may lie and still be a charge (clamped onto the
scale): half a percentage point, a rounding or calibration step at full or empty. Farther out
the gateway is reporting something that is not this battery's charge."""


class BridgeError(RtpBatteryError):
    """The gateway cannot do what the bridge needs (a clear reason, and what to set)."""


class ChargeReadingError(BridgeError):
    """The gateway's state-of-charge reading is not a charge (missing, not a finite number, or
    outside 0–100 % beyond `CHARGE_TOLERANCE_PERCENT`): the bridge treats it as no reading."""


def charge_percent_from(reading: object) -> float:
    """The gateway's raw reading (pypowerwall's `level(scale=False)`: whatever the gateway's
    JSON said) as a charge on [0, 100] %, or ChargeReadingError saying what was wrong.

    One check for every use, because each use fails differently on a bad value: NaN passes
    `<= reserve` as False (a discharge would go ahead), `math.ceil` raises on it, and the state's
    clamp turned it into 0 kWh."""
    if reading is None:
        raise ChargeReadingError("the gateway did not report its charge")
    if isinstance(reading, bool) or not isinstance(reading, int | float):
        raise ChargeReadingError(f"the gateway's charge {reading!r} is not a number")
    percent = float(reading)
    if not math.isfinite(percent):
        raise ChargeReadingError(f"the gateway's charge {percent} is not a finite number")
    if not -CHARGE_TOLERANCE_PERCENT <= percent <= 100.0 + CHARGE_TOLERANCE_PERCENT:
        raise ChargeReadingError(
            f"the gateway's charge {percent} % is outside 0–100 % "
            f"(± {CHARGE_TOLERANCE_PERCENT} tolerated)"
        )
    return min(100.0, max(0.0, percent))


class Gateway(Protocol):
    """The pypowerwall calls the bridge makes (`pypowerwall.Powerwall`'s own signatures)."""

    tedapi_mode: str

    def level(self, scale: bool = False) -> float | None: ...  # noqa: D102

    def get_mode(self, force: bool = False) -> Any: ...  # noqa: D102

    def get_reserve(self, scale: bool = True, force: bool = False) -> float | None: ...  # noqa: D102

    def set_operation(  # noqa: D102
        self, level: float | None = None, mode: str | None = None, jsonformat: bool = False
    ) -> Any: ...

    def dispatch_battery_power(self, power_watts: float, duration_seconds: int) -> Any: ...  # noqa: D102

    def resume_battery_operation(self) -> Any: ...  # noqa: D102

    def poll(self, api: str = ..., jsonformat: bool = False) -> Any: ...  # noqa: D102


@dataclass(frozen=True)
class OwnerSetting:
    """What the owner had set on the gateway before the bridge drove it."""

    mode: str
    reserve_percent: float


@dataclass
class Applied:
    """The command in force and what the bridge made of it."""

    command: BatteryCommand
    action: str
    """What the gateway was told: the command's action, or `idle` for a refused discharge."""


METER_AGGREGATES = "/api/meters/aggregates"
"""The gateway's power by meter (site, battery, load, solar), W."""


class PowerwallBridge:
    """Commands in, gateway calls out (see the module docstring)."""

    def __init__(
        self,
        gateway: Gateway,
        strategy: Strategy,
        capacity_kwh: float,
        power_kw: float,
        reserve_percent: float,
        poll_s: float = 30.0,
    ) -> None:
        self.gateway = gateway
        self.strategy = strategy
        self.capacity_kwh = capacity_kwh
        self.power_kw = power_kw
        self.reserve_percent = reserve_percent
        self.owner: OwnerSetting | None = None
        self.applied: Applied | None = None
        self.applied_ids: list[str] = []
        self.failures = 0
        self.on_failure: Callable[[str], None] = lambda kind: None
        """Hears each refused call (`drive_refused`, `restore_refused`): the service counts
        them in its metrics."""
        self.restore_pending = False
        """The owner's setting could not be written back: the Powerwall may still be forced,
        and each poll tries again."""
        self.charge_fault: str | None = None
        """Why the last charge read was no charge (None while it was one): the service logs
        it once until a good reading returns."""
        self.meter = MeterReads(poll_s)
        """The home's 5-minute reads from the gateway's load and solar power (meter_reads.py)."""
        self.meter_fault: str | None = None
        """Why the last load/solar poll failed (None while it worked), for one log line."""

    @property
    def forced(self) -> bool:
        """Whether the Powerwall may be running on the bridge's orders, not the owner's."""
        return self.applied is not None or self.restore_pending

    # -- start and stop ---------------------------------------------------------------------
    def start(self, remembered: OwnerSetting | None = None) -> OwnerSetting:
        """Read the owner's mode and reserve (and, for `dispatch`, that v1r is there).

        `remembered` is the setting a bridge that did not stop cleanly (SIGKILL, power cut)
        had read: the gateway may still be forced by it, so that setting is the owner's and is
        written back at once instead of taking the forced one for the owner's."""
        if self.strategy == "dispatch" and self.gateway.tedapi_mode != "v1r":
            raise BridgeError(
                "strategy dispatch needs the gateway's v1r TEDAPI (a paired RSA key): set "
                'powerwall.rsa_key_path and gw_pwd, or use strategy = "mode"; the gateway '
                f"connected in TEDAPI mode {self.gateway.tedapi_mode!r}"
            )
        mode = self.gateway.get_mode(force=True)
        reserve = self.gateway.get_reserve(scale=False, force=True)
        if not isinstance(mode, str) or reserve is None:
            raise BridgeError(
                "cannot read the gateway's operation mode and backup reserve (check "
                "powerwall.host and powerwall.password; firmware that hides /api/operation "
                "cannot be driven in strategy mode)"
            )
        if remembered is not None:
            self.owner = remembered
            log.warning(
                "the last bridge did not stop cleanly: restoring the owner's setting it had "
                "read (mode %s, reserve %.1f %%)",
                remembered.mode,
                remembered.reserve_percent,
            )
            self.release("restart after an unclean stop")
            return remembered
        self.owner = OwnerSetting(mode, float(reserve))
        log.info("owner's gateway setting: mode %s, reserve %.1f %%", mode, reserve)
        return self.owner

    def release(self, why: str) -> bool:
        """Give the Powerwall back to the owner's own setting; False if the gateway refused.

        Pending until the gateway says yes: a call that raises (the service catches it) or
        refuses leaves the Powerwall possibly forced, so it shows as forced and each poll
        tries again."""
        was_pending = self.restore_pending
        self.applied = None
        self.restore_pending = True
        if self.strategy == "dispatch":
            ok = self.gateway.resume_battery_operation() is not None
        else:
            assert self.owner is not None
            result = self.gateway.set_operation(
                level=self.owner.reserve_percent, mode=self.owner.mode
            )
            ok = result is not None
        if ok:
            self.restore_pending = False
            log.info("gave the Powerwall back to the owner's setting (%s)", why)
        else:
            self._failed("restore_refused")
            if not was_pending:  # once; each poll retries, and the metric counts
                log.error(
                    "could not restore the owner's Powerwall setting (%s): retrying at each "
                    "poll; check the app",
                    why,
                )
        return ok

    def _failed(self, kind: str) -> None:
        self.failures += 1
        self.on_failure(kind)

    # -- commands ---------------------------------------------------------------------------
    def on_command(self, payload: bytes, now_utc: float) -> str:
        """Validate and apply one command payload; what happened (for logs and tests)."""
        try:
            command = parse_command(payload)
        except PayloadError as error:
            return f"rejected: {error}"
        if command.valid_until_utc.timestamp() <= now_utc:
            return "rejected: expired"
        if command.hour_start_utc.timestamp() > now_utc + HOLD_S:
            return "rejected: not started yet"
        if command.decision_id in self.applied_ids:
            return "duplicate"
        action = self._apply(command, now_utc)
        if action is None:
            return "failed"
        self.applied_ids = [*self.applied_ids[-99:], command.decision_id]
        self.applied = Applied(command, action)
        return f"applied {action}"

    def read_charge_percent(self) -> float | None:
        """The gateway's charge, checked (`charge_percent_from`); None when it is no charge,
        with the reason in `charge_fault`."""
        try:
            charge_percent = charge_percent_from(self.gateway.level(scale=False))
        except ChargeReadingError as error:
            self.charge_fault = str(error)
            return None
        self.charge_fault = None
        return charge_percent

    def _apply(self, command: BatteryCommand, now_utc: float) -> str | None:
        action = command.action
        charge_percent = self.read_charge_percent()
        if action == "discharge" and (
            charge_percent is None or charge_percent <= self.reserve_percent
        ):
            log.info(
                "discharge refused at %s %% (reserve %.1f %%): idle",
                charge_percent,
                self.reserve_percent,
            )
            action = "idle"
        until = command.valid_until_utc.timestamp() + HOLD_S
        ok = self._drive(action, charge_percent, until - now_utc)
        if not ok:
            self._failed("drive_refused")
            log.error("the gateway refused %s for %s; restoring", action, command.decision_id)
            self.release("a gateway call failed")
            return None
        return action

    def _drive(self, action: str, charge_percent: float | None, seconds: float) -> bool:
        if self.strategy == "dispatch":
            watts = {"charge": -1.0, "discharge": 1.0, "idle": 0.0}[action] * self.power_kw * 1000
            duration = max(1, min(MAX_DISPATCH_S, math.ceil(seconds)))
            return self.gateway.dispatch_battery_power(watts, duration) is not None
        assert self.owner is not None
        if action == "charge":
            result = self.gateway.set_operation(level=self.owner.reserve_percent, mode="backup")
        elif action == "discharge":
            level = max(self.owner.reserve_percent, self.reserve_percent)
            result = self.gateway.set_operation(level=level, mode="self_consumption")
        else:
            hold = 100.0 if charge_percent is None else min(100.0, math.ceil(charge_percent))
            result = self.gateway.set_operation(level=hold, mode="self_consumption")
        return result is not None

    # -- the poll -----------------------------------------------------------------------------
    def poll(self, now_utc: float) -> BatteryState | None:
        """Release an expired command (or retry a refused restore), keep the reserve, and the
        state to publish (None when the gateway does not say its charge, or says one that is
        not a charge: never a made-up one)."""
        charge_percent = self.read_charge_percent()
        applied = self.applied
        if applied is None and self.restore_pending:
            self.release("retrying after a refused restore")
        elif (
            applied is not None and now_utc >= applied.command.valid_until_utc.timestamp() + HOLD_S
        ):
            self.release("no valid command holds the step")
        elif (
            applied is not None
            and self.strategy == "dispatch"
            and applied.action == "discharge"
            and charge_percent is not None
            and charge_percent <= self.reserve_percent
        ):
            left = applied.command.valid_until_utc.timestamp() + HOLD_S - now_utc
            if self._drive("idle", charge_percent, left):
                applied.action = "idle"
                log.info("reserve reached (%.1f %%): dispatch at 0 W", charge_percent)
            else:
                self.release("the reserve was reached and 0 W was refused")
        self._read_meter(now_utc)
        if charge_percent is None:
            return None
        return self.state(charge_percent, now_utc)

    def _read_meter(self, now_utc: float) -> None:
        """One load/solar sample from the gateway's meter aggregates (read here, not through
        the library's `load()`, which says 0 W when the gateway answers nothing); a failed or
        malformed answer is a gap in the reads, never the poll's end."""
        try:
            aggregates = self.gateway.poll(METER_AGGREGATES)
            load = aggregates["load"]["instant_power"]
            solar = aggregates["solar"]["instant_power"]
        except Exception as error:  # whatever the library or the answer raises: one lost sample
            self.meter_fault = f"{type(error).__name__}: {error}"
            load = solar = None
        else:
            self.meter_fault = None
        self.meter.add(now_utc, load, solar)

    def state(self, charge_percent: float, now_utc: float) -> BatteryState:
        """The `…/battery/state` payload for a charge read from the gateway and checked by
        `charge_percent_from` (so already on 0–100 %)."""
        applied = self.applied
        return BatteryState.model_validate(
            {
                "schema": 1,
                "charge_kwh": round(self.capacity_kwh * charge_percent / 100, 4),
                "capacity_kwh": self.capacity_kwh,
                "max_energy_per_hour_kwh": self.power_kw,
                "mode": "idle" if applied is None else applied.action,
                "applied_decision_id": None if applied is None else applied.command.decision_id,
                "as_of_utc": datetime.fromtimestamp(now_utc, UTC),
                "home_intervals": self.meter.intervals(now_utc),
            }
        )
