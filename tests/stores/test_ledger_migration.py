"""Ledgers written before slots existed are migrated in place, never recreated."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from controller.core.actions import Action
from controller.core.decision import Decision
from controller.errors import LedgerError
from controller.stores.ledger import HOURLY_SCHEMA, Ledger

HOUR = 1_717_218_000


def _old_ledger(path: Path, hours: int) -> None:
    """A ledger file exactly as the hourly releases wrote it, with some decided hours."""
    conn = sqlite3.connect(path)
    conn.executescript(HOURLY_SCHEMA)
    conn.execute("PRAGMA journal_mode=WAL")
    for k in range(hours):
        start = HOUR + 3600 * k
        conn.execute(
            "INSERT INTO decisions VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                start,
                f"site:{start}",
                "charge" if k % 2 else "idle",
                "policy",
                "m1",
                5.0,
                json.dumps([1.0, 2.0]),
                json.dumps([0.1, 0.2, 0.3]),
                start + 120.0,
                start + 3600,
                "",
                start + 121.0,
                float(k),
            ),
        )
    conn.commit()
    conn.close()


def test_an_hourly_ledger_is_migrated_in_place_keeping_every_row(tmp_path: Path) -> None:
    path = tmp_path / "ledger.sqlite3"
    _old_ledger(path, 5)
    inode = path.stat().st_ino
    ledger = Ledger(path)
    assert path.stat().st_ino == inode  # the same file, not a recreated one
    assert not [p for p in tmp_path.iterdir() if "corrupt" in p.name]
    rows = ledger.all()
    assert [d.hour_start_utc for d in rows] == [HOUR + 3600 * k for k in range(5)]
    assert all(d.slot_s == 3600 and d.valid_until_utc == d.hour_start_utc + 3600 for d in rows)
    assert ledger.is_published(HOUR + 3600) and ledger.total_reward_cents() == 10.0
    # first decision still wins for a migrated hour, and a 5-minute slot is its own row
    again = Decision(HOUR, "other", Action.DISCHARGE, "policy", "m2", 1.0, (), None, 0.0)
    assert ledger.record(again).decision_id == f"site:{HOUR}"
    slot = Decision(
        HOUR + 5 * 3600 + 300, "s", Action.CHARGE, "policy", "m", 1.0, (), None, 0.0, slot_s=300
    )
    stored = ledger.record(slot)
    assert stored.slot_s == 300 and stored.valid_until_utc == slot.hour_start_utc + 300
    ledger.close()
    reopened = Ledger(path)  # already migrated: opens as it is
    assert len(reopened.all()) == 6


def test_a_ledger_of_neither_schema_is_still_refused(tmp_path: Path) -> None:
    path = tmp_path / "ledger.sqlite3"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE decisions (hour_start_utc INTEGER PRIMARY KEY, action TEXT)")
    conn.commit()
    conn.close()
    with pytest.raises(LedgerError, match="columns"):
        Ledger(path)
    columns = [r[1] for r in sqlite3.connect(path).execute("PRAGMA table_info(decisions)")]
    assert columns == ["hour_start_utc", "action"]  # left untouched


def test_the_running_reward_total_matches_the_rows(tmp_path: Path) -> None:
    path = tmp_path / "ledger.sqlite3"
    _old_ledger(path, 4)  # rewards 0, 1, 2, 3
    ledger = Ledger(path)
    assert ledger.total_reward_cents() == 6.0
    ledger.set_reward(HOUR, 10.0)  # was 0
    ledger.set_reward(HOUR + 3600, -1.0)  # was 1
    ledger.set_reward(HOUR + 99 * 3600, 5.0)  # no such slot: nothing changes
    assert ledger.total_reward_cents() == 14.0
    ledger.close()
    assert Ledger(path).total_reward_cents() == 14.0


def test_a_day_is_whole_only_with_every_step_of_one_cadence_charged_and_booked(
    tmp_path: Path,
) -> None:
    """What `rtp_battery_day_perfect_foresight_cents` and `report` judge: a day missing a
    step, with a stateless step, of mixed cadences or still unsettled is not whole."""
    start = 1_717_390_800  # 2024-06-03 00:00 Chicago
    end = start + 24 * 3600

    def row(at: int, charge: float | None = 1.0, slot_s: int = 3600) -> Decision:
        return Decision(at, f"t:{at}", Action.IDLE, "policy", "m", charge, (), None, at, "", slot_s)

    def ledger_with(rows: list[Decision], rewarded: bool = True) -> Ledger:
        ledger = Ledger(tmp_path / f"l{len(list(tmp_path.iterdir()))}.sqlite3")
        for decision in rows:
            ledger.record(decision)
            if rewarded and decision.charge_kwh is not None:
                ledger.set_reward(decision.hour_start_utc, 1.0)
        return ledger

    hours = [row(start + h * 3600) for h in range(24)]
    assert ledger_with(hours).period_summary(start, end).whole(start, end)
    assert not ledger_with(hours[:12] + hours[13:]).period_summary(start, end).whole(start, end)
    assert not ledger_with(hours, rewarded=False).period_summary(start, end).whole(start, end)
    stateless = [*hours[:5], row(start + 5 * 3600, None), *hours[6:]]
    summary = ledger_with(stateless).period_summary(start, end)
    assert (summary.stateless, summary.unsettled, summary.whole(start, end)) == (1, 0, False)
    mixed = [*hours[:23], *(row(start + 23 * 3600 + k * 300, slot_s=300) for k in range(12))]
    summary = ledger_with(mixed).period_summary(start, end)
    assert summary.slot_s is None and not summary.whole(start, end)


def test_a_slot_ledger_gets_the_owners_table_in_place(tmp_path: Path) -> None:
    """A ledger from before the owner's mode (slots, no `owner_decisions`) keeps its file and
    rows and gains the table; opening it again migrates nothing twice."""
    path = tmp_path / "ledger.sqlite3"
    _old_ledger(path, 3)
    Ledger(path).close()  # hourly -> current
    conn = sqlite3.connect(path)
    conn.execute("DROP TABLE owner_decisions")  # now exactly the slot-era file
    conn.commit()
    conn.close()
    inode = path.stat().st_ino
    ledger = Ledger(path)
    assert path.stat().st_ino == inode
    assert len(ledger.all()) == 3 and not ledger.has_owner_decision(HOUR)
    owner = Decision(
        HOUR, "site:owner:1", Action.CHARGE, "owner_override", "owner", 5.0, (), None, 1.0
    )
    assert ledger.record_owner(owner).action is Action.CHARGE
    ledger.close()
    again = Ledger(path)  # the current file is not taken for the slot-era one
    assert again.has_owner_decision(HOUR) and len(again.all()) == 3
    again.close()
