"""The replay's own ledger: one CSV row per replayed hour (or 5-minute slot), readable after a kill.

The controller keeps its SQLite ledger; this is the world's account of what the battery
applied, which the fault harness and the plots compare against it (docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

from controller.core.timestamps import format_iso_utc, parse_iso_utc
from controller.price_files import atomic_write_text

__all__ = ["HourRecord", "LedgerFile"]


@dataclass
class HourRecord:
    """One row of the replay ledger (the CSV writes the start as ISO 8601 text).

    `hour_start_utc` is the start of the step the row books: an hour, or a 5-minute slot
    (`slot_s` = 300) whose `price_cents_per_kwh` is its hour's billed mean.
    """

    hour_start_utc: int
    price_cents_per_kwh: float
    action: str
    reason: str
    decision_id: str
    charge_before_kwh: float
    charge_after_kwh: float
    grid_kwh: float
    reward_cents: float
    missed: bool
    slot_s: int = 3600


class LedgerFile:
    """The replay's hour-by-hour CSV, appended and flushed one row at a time.

    Flushed, not fsynced: a killed replay finds every row it wrote (the OS holds them), which
    is what resuming needs; a power cut is not a case a simulation has to survive, and an
    fsync per row was a third of a lockstep step.
    """

    FIELDS: tuple[str, ...] = tuple(HourRecord.__dataclass_fields__)

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)

    def rows(self) -> list[HourRecord]:
        """Every row so far."""
        if not self.path.is_file():
            return []
        with self.path.open(newline="", encoding="utf-8") as handle:
            return [_record(row) for row in csv.DictReader(handle)]

    def keep_before(self, hour_start_utc: int) -> None:
        """Drop rows for steps at or after `hour_start_utc` (a resumed step is redone)."""
        kept = [r for r in self.rows() if r.hour_start_utc < hour_start_utc]
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.FIELDS)
        writer.writerows(_cells(r) for r in kept)
        atomic_write_text(self.path, out.getvalue())

    def append(self, record: HourRecord) -> None:
        """Append one row (on disk for any later reader, even after a kill)."""
        with self.path.open("a", newline="", encoding="utf-8") as handle:
            csv.writer(handle, lineterminator="\n").writerow(_cells(record))


def _cells(record: HourRecord) -> list[object]:
    """A record's CSV cells: the hour as ISO 8601 UTC text, the rest as they are."""
    cells: list[object] = [getattr(record, f) for f in LedgerFile.FIELDS]
    cells[0] = format_iso_utc(record.hour_start_utc)
    return cells


def _record(row: dict[str, str]) -> HourRecord:
    return HourRecord(
        parse_iso_utc(row["hour_start_utc"]),
        float(row["price_cents_per_kwh"]),
        row["action"],
        row["reason"],
        row["decision_id"],
        float(row["charge_before_kwh"]),
        float(row["charge_after_kwh"]),
        float(row["grid_kwh"]),
        float(row["reward_cents"]),
        row["missed"] == "True",
        int(row.get("slot_s") or 3600),  # files written before slots have no such column
    )
