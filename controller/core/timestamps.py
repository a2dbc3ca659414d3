"""UTC instants as integer epoch seconds, and their ISO 8601 text form.

Everything is bucketed by UTC instant (Chicago offsets are whole hours, and DST days have 23 or
25 local hours); local time only appears at the ComEd API edge.
"""

from __future__ import annotations

from datetime import UTC, datetime
from zoneinfo import ZoneInfo

__all__ = ["CHICAGO", "FIVE_MINUTES_S", "HOUR_S", "floor_hour", "format_iso_utc", "parse_iso_utc"]

CHICAGO = ZoneInfo("America/Chicago")
"""ComEd's wall clock: the one Chicago zone every layer uses (DST days are 23 or 25 h)."""

HOUR_S = 3600
FIVE_MINUTES_S = 300


def parse_iso_utc(text: str) -> int:
    """Parse `2024-05-01T05:00:00Z` (or with an explicit offset) to epoch seconds.

    A timestamp without an offset is rejected: a naive time is ambiguous on DST days.
    """
    value = text.strip()
    if value.endswith("Z"):
        value = value[:-1] + "+00:00"
    moment = datetime.fromisoformat(value)
    if moment.tzinfo is None:
        raise ValueError(
            f"timestamp {text!r} has no UTC offset; write it like 2024-05-01T05:00:00Z"
        )
    return int(moment.timestamp())


def format_iso_utc(epoch_s: int) -> str:
    """Epoch seconds → `YYYY-MM-DDTHH:MM:SSZ`."""
    return datetime.fromtimestamp(int(epoch_s), tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def floor_hour(epoch_s: int) -> int:
    """Start of the UTC hour containing `epoch_s`."""
    return int(epoch_s) - int(epoch_s) % HOUR_S
