"""MQTT wire formats (docs/ARCHITECTURE.md), parsed at the edge into typed, validated objects.

Every payload is JSON with a `schema` version. A payload that does not parse, has unknown or
missing fields, or values out of range raises `PayloadError` and changes nothing.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime, timedelta
from typing import Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from controller.core.actions import ACTION_NAMES
from controller.core.owner_mode import MAX_OVERRIDE_S, ModeName
from controller.errors import RtpBatteryError

__all__ = [
    "HOME_INTERVAL_S",
    "MAX_HOME_INTERVALS",
    "BatteryCommand",
    "BatteryState",
    "HomeInterval",
    "ModeRequest",
    "ModeState",
    "PayloadError",
    "SimClock",
    "iso_utc",
    "parse_command",
    "parse_mode_request",
    "parse_sim_clock",
    "parse_state",
]

MAX_PAYLOAD_BYTES = 64 * 1024

ActionName = Literal["idle", "charge", "discharge"]
assert set(ACTION_NAMES) == {"idle", "charge", "discharge"}


class PayloadError(RtpBatteryError, ValueError):
    """An MQTT payload was rejected; the message says why.

    `kind` names the problem in a few words (a field, `too_large`, `expiry`, …): logs say each
    kind once and metrics count by it, so it must come from a small fixed set — never from
    the payload's own values, which an attacker chooses.
    """

    def __init__(self, message: str, kind: str = "payload") -> None:
        super().__init__(message)
        self.kind = kind


def iso_utc(moment: datetime) -> str:
    """`YYYY-MM-DDTHH:MM:SSZ` for an aware datetime."""
    return moment.astimezone(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


EARLIEST_UTC = datetime(2000, 1, 1, tzinfo=UTC)
LATEST_UTC = datetime(2200, 1, 1, tzinfo=UTC)
"""Every timestamp on the wire lies in [EARLIEST_UTC, LATEST_UTC): far enough either side for
any real message, near enough that adding a week or formatting it can never overflow
(`9999-12-31T23:59:59-14:00` is year 10000 in UTC, which `astimezone` cannot represent)."""


def _aware_utc(value: datetime) -> datetime:
    """The timestamp in UTC; a ValueError (which pydantic turns into a validation error) for a
    naive one or one outside the plausible range — never an OverflowError."""
    if value.tzinfo is None:
        raise ValueError("timestamp needs a UTC offset (use ...Z)")
    try:
        utc = value.astimezone(UTC)
    except (OverflowError, ValueError):
        raise ValueError("timestamp out of range") from None
    if not EARLIEST_UTC <= utc < LATEST_UTC:
        raise ValueError(
            f"timestamp out of range (must lie in [{EARLIEST_UTC.year}, {LATEST_UTC.year}))"
        )
    return utc


class _Wire(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def to_json(self) -> bytes:
        """Compact JSON bytes with timestamps as ISO 8601 Z."""
        data = self.model_dump(mode="json", by_alias=True)
        for key, value in data.items():
            if key.endswith("_utc") and isinstance(value, str):
                data[key] = iso_utc(datetime.fromisoformat(value))
        return json.dumps(data, separators=(",", ":")).encode()


_W = TypeVar("_W", bound=_Wire)


class BatteryCommand(_Wire):
    """`…/battery/command`: what the battery does for one hour."""

    schema_version: Literal[1] = Field(default=1, alias="schema")
    hour_start_utc: datetime
    action: ActionName
    decision_id: str = Field(min_length=1, max_length=200)
    issued_at_utc: datetime
    valid_until_utc: datetime
    reason: str = Field(min_length=1, max_length=100)
    model_id: str = Field(max_length=200)

    _utc = field_validator("hour_start_utc", "issued_at_utc", "valid_until_utc")(_aware_utc)


MAX_HOME_INTERVALS = 24
"""Metered intervals one state may carry: the last two hours of 5-minute reads, so a daemon
that missed a few states (a reconnect) still sees every interval."""
HOME_INTERVAL_S = 300
HOME_INTERVAL_LIMIT_KWH = 200.0 * HOME_INTERVAL_S / 3600
"""A 5-minute interval above 200 kW is a unit error, not a home (core/home_energy.py)."""


class HomeInterval(_Wire):
    """The home's metered energy in one 5-minute interval, stamped at its end (each energy a
    JSON number: `true` or `"0.1"` is no reading, as the bridge's own samples are not)."""

    interval_end_utc: datetime
    load_kwh: float = Field(ge=0, le=HOME_INTERVAL_LIMIT_KWH, allow_inf_nan=False, strict=True)
    pv_kwh: float = Field(
        default=0.0, ge=0, le=HOME_INTERVAL_LIMIT_KWH, allow_inf_nan=False, strict=True
    )

    @property
    def load_kw(self) -> float:
        """The interval's mean load power."""
        return self.load_kwh * 3600 / HOME_INTERVAL_S

    @property
    def pv_kw(self) -> float:
        """The interval's mean PV power."""
        return self.pv_kwh * 3600 / HOME_INTERVAL_S

    @field_validator("interval_end_utc")
    @classmethod
    def _on_the_grid(cls, value: datetime) -> datetime:
        utc = _aware_utc(value)
        if int(utc.timestamp()) % HOME_INTERVAL_S or utc.microsecond:
            raise ValueError("a 5-minute interval ends on a multiple of 5 minutes")
        return utc


class BatteryState(_Wire):
    """`…/battery/state`: the battery's charge and what it last applied; a battery behind the
    meter also reports the home's metered load (and PV) of its last intervals."""

    schema_version: Literal[1] = Field(default=1, alias="schema")
    charge_kwh: float = Field(ge=0, allow_inf_nan=False, strict=True)
    capacity_kwh: float = Field(gt=0, allow_inf_nan=False, strict=True)
    max_energy_per_hour_kwh: float = Field(gt=0, allow_inf_nan=False, strict=True)
    mode: ActionName
    applied_decision_id: str | None = Field(default=None, max_length=200)
    as_of_utc: datetime
    home_intervals: list[HomeInterval] = Field(default_factory=list, max_length=MAX_HOME_INTERVALS)
    """Oldest first, each ended by `as_of_utc` (optional: a battery with nothing behind the
    meter, and every payload written before it, sends none)."""

    _utc = field_validator("as_of_utc")(_aware_utc)


def _parse(model: type[_W], payload: bytes, what: str) -> _W:
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise PayloadError(f"{what} payload of {len(payload)} bytes is too large", "too_large")
    try:
        parsed = model.model_validate_json(payload)
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "payload"
        top = str(first["loc"][0]) if first["loc"] else ""  # a nested field counts as its own
        kind = top if top in model.model_fields or top in _ALIASES else "payload"
        raise PayloadError(f"{what} rejected: {where}: {first['msg']}", kind) from None
    return parsed


_ALIASES = frozenset({"schema"})
"""Wire names that are not field names (`schema` is `schema_version`)."""


def parse_command(payload: bytes) -> BatteryCommand:
    """Validate a command payload (PayloadError on anything wrong)."""
    return _parse(BatteryCommand, payload, "battery command")


def parse_state(payload: bytes) -> BatteryState:
    """Validate a battery state payload; charge above capacity is rejected too."""
    state = _parse(BatteryState, payload, "battery state")
    if state.charge_kwh > state.capacity_kwh + 1e-9:
        raise PayloadError(
            f"battery state rejected: charge_kwh {state.charge_kwh} exceeds "
            f"capacity_kwh {state.capacity_kwh}",
            "charge_kwh",
        )
    ends = [i.interval_end_utc for i in state.home_intervals]
    oldest = state.as_of_utc - timedelta(seconds=(MAX_HOME_INTERVALS + 1) * HOME_INTERVAL_S)
    if ends != sorted(set(ends)) or (ends and not oldest <= ends[0] <= ends[-1] <= state.as_of_utc):
        raise PayloadError(
            "battery state rejected: home_intervals must be ascending, distinct, ended by "
            "as_of_utc and within the two hours before it",
            "home_intervals",
        )
    return state


class SimClock(_Wire):
    """`…/sim/clock`: the replay's simulated time (lockstep simulation only)."""

    schema_version: Literal[1] = Field(default=1, alias="schema")
    now_utc: datetime
    day_ahead_until_utc: datetime | None = None
    """Where the replayed day-ahead series ends: no day later than this will ever be
    published, so the controller neither waits for it nor warns about it."""

    _utc = field_validator("now_utc")(_aware_utc)

    @field_validator("day_ahead_until_utc")
    @classmethod
    def _until_utc(cls, value: datetime | None) -> datetime | None:
        return None if value is None else _aware_utc(value)


def parse_sim_clock(payload: bytes) -> SimClock:
    """Validate a simulated-clock payload."""
    return _parse(SimClock, payload, "sim clock")


class ModeRequest(_Wire):
    """`…/controller/mode/set`: the owner's mode change (core/owner_mode.py). JSON, or just
    the mode's name — what Home Assistant's select sends; `until_utc` or `for_minutes` (not
    both) ends a forced mode, at most `MAX_OVERRIDE_S` ahead (checked on receipt)."""

    schema_version: Literal[1] = Field(default=1, alias="schema")
    mode: ModeName
    until_utc: datetime | None = None
    for_minutes: float | None = Field(
        default=None, gt=0, le=MAX_OVERRIDE_S / 60, allow_inf_nan=False
    )

    @field_validator("until_utc")
    @classmethod
    def _until(cls, value: datetime | None) -> datetime | None:
        return None if value is None else _aware_utc(value)

    def expiry_utc(self, now_utc: float, max_ahead_s: float) -> float | None:
        """When the mode ends (None: until changed); PayloadError if both ways are given,
        or it is past, or further ahead than `max_ahead_s`."""
        if self.until_utc is not None and self.for_minutes is not None:
            raise PayloadError(
                "mode request rejected: give until_utc or for_minutes, not both", "both_expiries"
            )
        if self.until_utc is not None:
            until = self.until_utc.timestamp()
        elif self.for_minutes is not None:
            until = now_utc + self.for_minutes * 60
        else:
            return None
        if self.mode == "auto":
            raise PayloadError("mode request rejected: auto takes no expiry", "auto_expiry")
        if until <= now_utc or until > now_utc + max_ahead_s:
            raise PayloadError(
                f"mode request rejected: expiry {iso_utc(datetime.fromtimestamp(until, UTC))} "
                f"must be in the future and at most {max_ahead_s / 86400:g} days ahead",
                "expiry",
            )
        return until


def parse_mode_request(payload: bytes) -> ModeRequest:
    """A mode request: JSON (`{"mode": "charge", "for_minutes": 90}`), or a bare mode name."""
    text = payload.strip()
    if text and not text.startswith(b"{"):
        name = text.decode("utf-8", errors="replace")
        text = json.dumps({"mode": name}).encode()
    return _parse(ModeRequest, text, "mode request")


class ModeState(_Wire):
    """`…/controller/mode` (retained): the owner's mode in force, and what was set."""

    schema_version: Literal[1] = Field(default=1, alias="schema")
    mode: ModeName
    """In force now (`auto` once a forced mode has expired): Home Assistant's select shows it."""
    set_mode: ModeName
    until_utc: datetime | None
    set_at_utc: datetime | None
    revision: int
    description: str
