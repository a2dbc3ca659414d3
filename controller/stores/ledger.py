"""Decision ledger in SQLite: one row per decided slot (an hour, or a 5-minute slot), first
decision wins.

The primary key is the slot's start (`slot_s` says how long it is), so a second, different
decision for a slot cannot be written: a re-run reads the stored one back and republishes it.
Ledgers written before slots existed (keyed by `hour_start_utc`) are migrated in place on
first open: the column is renamed and every old row gets `slot_s` = 3600 — never recreated.
`published_at_utc` records whether the command reached the broker; `reward_cents` is filled in
once the slot's price is known (mark-to-market P&L).

The owner's decisions (a forced mode, core/owner_mode.py) live beside them in
`owner_decisions`, keyed by their own `decision_id`, any number per step: the policy's row
stays first-wins, and a step's reward is booked on it for the action of the last command
published for the step (the owner's, if one was). A ledger from before the owner's mode gets
the table in place on first open.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from controller.core.actions import Action
from controller.core.decision import Decision
from controller.core.owner_mode import OWNER_MODEL_ID, REASON_OWNER_OVERRIDE
from controller.errors import CorruptDatabaseError, LedgerError
from controller.stores.sqlite import Database, Migration

__all__ = ["HOURLY_SCHEMA", "Ledger", "PeriodSummary"]

HOURLY_SCHEMA = """
CREATE TABLE IF NOT EXISTS decisions (
    hour_start_utc INTEGER PRIMARY KEY,
    decision_id TEXT NOT NULL UNIQUE,
    action TEXT NOT NULL,
    reason TEXT NOT NULL,
    model_id TEXT NOT NULL,
    charge_kwh REAL,
    prices_json TEXT NOT NULL,
    q_values_json TEXT,
    decided_at_utc REAL NOT NULL,
    valid_until_utc INTEGER NOT NULL,
    detail TEXT NOT NULL,
    published_at_utc REAL,
    reward_cents REAL
);
"""
"""The ledger before slots (kept to recognise and migrate old files)."""

SCHEMA = """
CREATE TABLE IF NOT EXISTS decisions (
    slot_start_utc INTEGER PRIMARY KEY,
    decision_id TEXT NOT NULL UNIQUE,
    action TEXT NOT NULL,
    reason TEXT NOT NULL,
    model_id TEXT NOT NULL,
    charge_kwh REAL,
    prices_json TEXT NOT NULL,
    q_values_json TEXT,
    decided_at_utc REAL NOT NULL,
    valid_until_utc INTEGER NOT NULL,
    detail TEXT NOT NULL,
    published_at_utc REAL,
    reward_cents REAL,
    slot_s INTEGER NOT NULL DEFAULT 3600
);
"""
OWNER_SCHEMA = """
CREATE TABLE IF NOT EXISTS owner_decisions (
    decision_id TEXT PRIMARY KEY,
    slot_start_utc INTEGER NOT NULL,
    slot_s INTEGER NOT NULL,
    action TEXT NOT NULL,
    charge_kwh REAL,
    decided_at_utc REAL NOT NULL,
    valid_until_utc INTEGER NOT NULL,
    detail TEXT NOT NULL,
    published_at_utc REAL
);
CREATE INDEX IF NOT EXISTS owner_decisions_by_step
    ON owner_decisions (slot_start_utc, decided_at_utc);
"""
"""The owner's decisions (core/owner_mode.py): any number per step, beside the policy's one."""

SLOT_SCHEMA = SCHEMA
"""The ledger with slots but before the owner's mode (kept to recognise and migrate it)."""
SCHEMA = SLOT_SCHEMA + OWNER_SCHEMA
SLOT_MIGRATION = Migration(
    HOURLY_SCHEMA,
    "ALTER TABLE decisions RENAME COLUMN hour_start_utc TO slot_start_utc;"
    "ALTER TABLE decisions ADD COLUMN slot_s INTEGER NOT NULL DEFAULT 3600;" + OWNER_SCHEMA,
)
OWNER_MIGRATION = Migration(SLOT_SCHEMA, OWNER_SCHEMA)


def _to_decision(row: sqlite3.Row) -> Decision:
    q = json.loads(row["q_values_json"]) if row["q_values_json"] else None
    return Decision(
        hour_start_utc=row["slot_start_utc"],
        decision_id=row["decision_id"],
        action=Action.from_wire_name(row["action"]),
        reason=row["reason"],
        model_id=row["model_id"],
        charge_kwh=row["charge_kwh"],
        prices_cents_per_kwh=tuple(json.loads(row["prices_json"])),
        q_values=None if q is None else tuple(q),
        decided_at_utc=row["decided_at_utc"],
        detail=row["detail"],
        slot_s=row["slot_s"],
    )


def _to_owner_decision(row: sqlite3.Row) -> Decision:
    return Decision(
        hour_start_utc=row["slot_start_utc"],
        decision_id=row["decision_id"],
        action=Action.from_wire_name(row["action"]),
        reason=REASON_OWNER_OVERRIDE,
        model_id=OWNER_MODEL_ID,
        charge_kwh=row["charge_kwh"],
        prices_cents_per_kwh=(),
        q_values=None,
        decided_at_utc=row["decided_at_utc"],
        detail=row["detail"],
        slot_s=row["slot_s"],
    )


@dataclass(frozen=True)
class PeriodSummary:
    """The steps of a period, as a day's hindsight must check them first."""

    steps: int
    unsettled: int
    """Steps with a battery charge whose reward is not booked yet (their hour has not settled)."""
    stateless: int
    """Steps decided without a battery state: never rewarded, so the period is never whole."""
    first_start_utc: int | None
    first_charge_kwh: float | None
    slot_s: int | None
    """The steps' common length (3600 or 300); None when the period mixes both."""

    def whole(self, start_utc: int, end_utc: int) -> bool:
        """Every step of the period is there, of one cadence, with a charge, and booked."""
        if self.slot_s is None or self.first_start_utc != start_utc:
            return False
        expected = (end_utc - start_utc) // self.slot_s
        return self.steps == expected and not self.unsettled and not self.stateless


class Ledger:
    """`ledger.sqlite3` under the state directory.

    A missing file is created (first start); an existing but unusable one (corrupt, not SQLite,
    0 bytes, no `decisions` table) raises `LedgerError` and is left untouched, because a fresh
    ledger would decide again hours that were already decided and published.

    `durable` (the default, and always on the system clock) fsyncs each decision, so it
    survives a power cut. A replay's simulated clock opens it with `durable=False`: WAL still
    keeps every committed decision across a SIGKILL (the fault matrix kills it so), and a power
    cut in a simulation loses nothing real — while the fsync was a tenth of a lockstep step.
    """

    def __init__(self, path: Path, durable: bool = True) -> None:
        try:
            self._db = Database(
                path, SCHEMA, migrations=(SLOT_MIGRATION, OWNER_MIGRATION), durable=durable
            )
        except CorruptDatabaseError as error:
            raise LedgerError(str(path), error.problem) from error
        self._total_reward_cents = self._summed_reward_cents()

    def record(self, decision: Decision) -> Decision:
        """Store `decision` unless its slot is decided already; return the stored one."""
        with self._db.transaction() as conn:
            conn.execute(
                "INSERT OR IGNORE INTO decisions (slot_start_utc, decision_id, action, reason, "
                "model_id, charge_kwh, prices_json, q_values_json, decided_at_utc, "
                "valid_until_utc, detail, slot_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    decision.hour_start_utc,
                    decision.decision_id,
                    decision.action.wire_name,
                    decision.reason,
                    decision.model_id,
                    decision.charge_kwh,
                    json.dumps(list(decision.prices_cents_per_kwh)),
                    None if decision.q_values is None else json.dumps(list(decision.q_values)),
                    decision.decided_at_utc,
                    decision.valid_until_utc,
                    decision.detail,
                    decision.slot_s,
                ),
            )
        stored = self.get(decision.hour_start_utc)
        assert stored is not None
        return stored

    def get(self, slot_start_utc: int) -> Decision | None:
        """The decision of the slot starting then, if any."""
        rows = self._db.query("SELECT * FROM decisions WHERE slot_start_utc = ?", (slot_start_utc,))
        return _to_decision(rows[0]) if rows else None

    def is_published(self, slot_start_utc: int) -> bool:
        """Whether the hour's command reached the broker."""
        rows = self._db.query(
            "SELECT published_at_utc FROM decisions WHERE slot_start_utc = ?", (slot_start_utc,)
        )
        return bool(rows) and rows[0]["published_at_utc"] is not None

    def mark_published(self, slot_start_utc: int, at_utc: float) -> None:
        """Record the first successful publish (not fsynced: after a power cut the same
        decision is published again, which the battery treats as a duplicate)."""
        with self._db.transaction(durable=False) as conn:
            conn.execute(
                "UPDATE decisions SET published_at_utc = ? WHERE slot_start_utc = ? "
                "AND published_at_utc IS NULL",
                (at_utc, slot_start_utc),
            )

    # -- the owner's decisions ------------------------------------------------------------
    def record_owner(self, decision: Decision) -> Decision:
        """Store an owner's decision unless its id is stored already; return the stored one."""
        with self._db.transaction() as conn:
            conn.execute(
                "INSERT OR IGNORE INTO owner_decisions (decision_id, slot_start_utc, slot_s, "
                "action, charge_kwh, decided_at_utc, valid_until_utc, detail) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    decision.decision_id,
                    decision.hour_start_utc,
                    decision.slot_s,
                    decision.action.wire_name,
                    decision.charge_kwh,
                    decision.decided_at_utc,
                    decision.valid_until_utc,
                    decision.detail,
                ),
            )
        stored = self.owner_decision(decision.decision_id)
        assert stored is not None
        return stored

    def owner_decision(self, decision_id: str) -> Decision | None:
        """The owner's decision with this id, if stored."""
        rows = self._db.query("SELECT * FROM owner_decisions WHERE decision_id = ?", (decision_id,))
        return _to_owner_decision(rows[0]) if rows else None

    def has_owner_decision(self, slot_start_utc: int) -> bool:
        """Whether the owner decided anything for the step starting then."""
        rows = self._db.query(
            "SELECT 1 FROM owner_decisions WHERE slot_start_utc = ? LIMIT 1", (slot_start_utc,)
        )
        return bool(rows)

    def owner_is_published(self, decision_id: str) -> bool:
        """Whether the owner's decision reached the broker."""
        rows = self._db.query(
            "SELECT published_at_utc FROM owner_decisions WHERE decision_id = ?", (decision_id,)
        )
        return bool(rows) and rows[0]["published_at_utc"] is not None

    def mark_owner_published(self, decision_id: str, at_utc: float) -> None:
        """Record the owner's decision's first successful publish (as `mark_published`)."""
        with self._db.transaction(durable=False) as conn:
            conn.execute(
                "UPDATE owner_decisions SET published_at_utc = ? WHERE decision_id = ? "
                "AND published_at_utc IS NULL",
                (at_utc, decision_id),
            )

    def owner_published_between(self, start_utc: int, end_utc: int) -> dict[int, Decision]:
        """For each step starting in [start_utc, end_utc) that the owner overrode: the last
        owner's decision published for it (the command the battery ran last)."""
        rows = self._db.query(
            "SELECT * FROM owner_decisions WHERE slot_start_utc >= ? AND slot_start_utc < ? "
            "AND published_at_utc IS NOT NULL ORDER BY slot_start_utc, published_at_utc, rowid",
            (start_utc, end_utc),
        )
        return {row["slot_start_utc"]: _to_owner_decision(row) for row in rows}

    def effective(self, slot_start_utc: int) -> Decision | None:
        """The step's command as it stands: the owner's last published one, else the policy's."""
        owner = self.owner_published_between(slot_start_utc, slot_start_utc + 1)
        return owner.get(slot_start_utc) or self.get(slot_start_utc)

    def unrewarded_since(self, start_utc: int) -> list[Decision]:
        """Decisions since `start_utc` whose reward is not known yet."""
        rows = self._db.query(
            "SELECT * FROM decisions WHERE slot_start_utc >= ? AND "
            "reward_cents IS NULL AND charge_kwh IS NOT NULL "
            "ORDER BY slot_start_utc",
            (start_utc,),
        )
        return [_to_decision(r) for r in rows]

    def set_reward(self, slot_start_utc: int, reward_cents: float) -> None:
        """Fill in an hour's mark-to-market reward (not fsynced: it is recomputed from the
        prices if a power cut loses it)."""
        with self._db.transaction(durable=False) as conn:
            row = conn.execute(
                "SELECT reward_cents FROM decisions WHERE slot_start_utc = ?", (slot_start_utc,)
            ).fetchone()
            conn.execute(
                "UPDATE decisions SET reward_cents = ? WHERE slot_start_utc = ?",
                (reward_cents, slot_start_utc),
            )
            if row is not None:  # under the store's lock, with the write it mirrors
                total = self._total_reward_cents or 0.0
                self._total_reward_cents = total + reward_cents - (row[0] or 0.0)

    def total_reward_cents(self) -> float | None:
        """Mark-to-market P&L so far, None until a step's reward is booked (unknown, not an
        even 0): summed once at open, then kept up to date by `set_reward` (the daemon is the
        ledger's only writer; a per-hour SUM over every row made a year's replay quadratic)."""
        return self._total_reward_cents

    def reward_cents_between(self, start_utc: int, end_utc: int) -> float:
        """Mark-to-market P&L booked for the steps starting in [start_utc, end_utc)."""
        rows = self._db.query(
            "SELECT COALESCE(SUM(reward_cents), 0) AS s FROM decisions "
            "WHERE slot_start_utc >= ? AND slot_start_utc < ?",
            (start_utc, end_utc),
        )
        return float(rows[0]["s"])

    def booked_between(self, start_utc: int, end_utc: int) -> list[tuple[Decision, float | None]]:
        """Each step starting in [start_utc, end_utc), oldest first, as it was run (the
        owner's last published decision where the owner overrode it), with its reward (None:
        not settled yet)."""
        rows = self._db.query(
            "SELECT * FROM decisions WHERE slot_start_utc >= ? AND slot_start_utc < ? "
            "ORDER BY slot_start_utc",
            (start_utc, end_utc),
        )
        owner = self.owner_published_between(start_utc, end_utc)
        return [
            (owner.get(r["slot_start_utc"]) or _to_decision(r), r["reward_cents"]) for r in rows
        ]

    def period_summary(self, start_utc: int, end_utc: int) -> PeriodSummary:
        """What a day's hindsight needs to know of the steps starting in [start_utc, end_utc)."""
        row = self._db.query(
            "SELECT COUNT(*) AS n, MIN(slot_start_utc) AS first, MIN(slot_s) AS lo, "
            "MAX(slot_s) AS hi, SUM(reward_cents IS NULL AND charge_kwh IS NOT NULL) AS open, "
            "SUM(charge_kwh IS NULL) AS stateless "
            "FROM decisions WHERE slot_start_utc >= ? AND slot_start_utc < ?",
            (start_utc, end_utc),
        )[0]
        if row["first"] is None:
            return PeriodSummary(0, 0, 0, None, None, None)
        charge = self._db.query(
            "SELECT charge_kwh FROM decisions WHERE slot_start_utc = ?", (row["first"],)
        )[0]["charge_kwh"]
        slot_s = row["lo"] if row["lo"] == row["hi"] else None
        return PeriodSummary(
            int(row["n"]),
            int(row["open"] or 0),
            int(row["stateless"] or 0),
            int(row["first"]),
            charge,
            slot_s,
        )

    def _summed_reward_cents(self) -> float | None:
        total = self._db.query("SELECT SUM(reward_cents) AS s FROM decisions")[0]["s"]
        return None if total is None else float(total)

    def all(self) -> list[Decision]:
        """Every decision, oldest first."""
        return [
            _to_decision(r)
            for r in self._db.query("SELECT * FROM decisions ORDER BY slot_start_utc")
        ]

    def close(self) -> None:
        """Close the database."""
        self._db.close()
