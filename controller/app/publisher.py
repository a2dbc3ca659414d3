"""The end of every step, whatever its cadence: record the decision, publish it, count it.

A guardrail idle before the step's decide-by is not the step's decision (the input it lacks
may still arrive, and the first decision recorded wins the step), so it stays pending. A
decision the ledger takes is published retained/QoS 1 — the owner's instead while a forced
mode holds (owner_override.py) — and marked published once the broker took it. A ledger that
cannot record (a full disk) idles the step instead (`storage_error`, storage_guard.py), and
the idle is recorded at the next tick that can write. docs/ARCHITECTURE.md traces one step.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import partial

from controller.app.owner_override import OwnerOverride
from controller.app.ports import CommandSink, Metrics
from controller.app.storage_guard import StorageGuard
from controller.core.decision import Decision, storage_error_decision
from controller.core.guardrails import GUARDRAIL_REASONS
from controller.core.timestamps import HOUR_S, format_iso_utc
from controller.errors import StorageWriteError
from controller.stores.ledger import Ledger
from controller.wire.messages import BatteryCommand

__all__ = ["Publisher", "TickResult", "command_for", "decision_record"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TickResult:
    """What a tick did: a decision (new or republished), or pending with the reason."""

    decision: Decision | None
    published: bool
    new: bool
    pending_detail: str = ""


def command_for(decision: Decision, issued_at_utc: float) -> BatteryCommand:
    """The wire command for a decision."""
    return BatteryCommand.model_validate(
        {
            "schema": 1,
            "hour_start_utc": datetime.fromtimestamp(decision.hour_start_utc, tz=UTC),
            "action": decision.action.wire_name,
            "decision_id": decision.decision_id,
            "issued_at_utc": datetime.fromtimestamp(issued_at_utc, tz=UTC),
            "valid_until_utc": datetime.fromtimestamp(decision.valid_until_utc, tz=UTC),
            "reason": decision.reason,
            "model_id": decision.model_id,
        }
    )


def decision_record(decision: Decision) -> dict[str, object]:
    """JSON-ready record (decide-once output and `…/controller/decision`)."""
    return {
        "hour_start_utc": format_iso_utc(decision.hour_start_utc),
        "decision_id": decision.decision_id,
        "action": decision.action.wire_name,
        "reason": decision.reason,
        "detail": decision.detail,
        "model_id": decision.model_id,
        "charge_kwh": decision.charge_kwh,
        "q_values": None if decision.q_values is None else list(decision.q_values),
        "prices_cents_per_kwh": list(decision.prices_cents_per_kwh),
        "decided_at_utc": format_iso_utc(int(decision.decided_at_utc)),
        "valid_until_utc": format_iso_utc(decision.valid_until_utc),
    }


class Publisher:
    """Records, publishes and counts the steps' decisions (see the module docstring)."""

    def __init__(
        self,
        ledger: Ledger,
        sink: CommandSink | None,
        metrics: Metrics,
        storage: StorageGuard,
        owner: OwnerOverride | None,
    ) -> None:
        self.ledger = ledger
        self.sink = sink
        self.metrics = metrics
        self.storage = storage
        self.owner = owner
        self._publish_failing = False
        """A command publish failed and no publish has succeeded since (logged once)."""
        self._unrecorded: dict[int, Decision] = {}
        """Steps idled because the ledger could not record their decision (storage_guard.py),
        by step start: recorded at the next tick that can write the ledger."""

    def commit(
        self, decision: Decision, now_utc: float, decide_by_utc: float, started: float
    ) -> TickResult:
        """Record, publish and count a decision (`started`: the tick's monotonic start)."""
        if decision.reason in GUARDRAIL_REASONS and now_utc < decide_by_utc:
            return TickResult(None, False, new=False, pending_detail=f"{decision.detail}; retrying")
        try:
            stored = self.ledger.record(decision)
        except StorageWriteError as error:
            self.storage.failed("ledger", error, "the step idles instead (storage_error)")
            return self._storage_idle(decision, now_utc, error)
        self.storage.succeeded("ledger")
        new = stored == decision
        published = self.publish(stored, now_utc)
        if new:
            self.metrics.decision_made(
                stored.action.wire_name, stored.reason, time.monotonic() - started, now_utc
            )
            log.info(
                "decided %s for %s%s (%s%s)",
                stored.action.wire_name,
                "" if stored.slot_s == HOUR_S else "slot ",
                format_iso_utc(stored.hour_start_utc),
                stored.reason,
                f": {stored.detail}" if stored.detail else "",
            )
        return TickResult(stored, published, new=new)

    def publish(self, decision: Decision, now_utc: float) -> bool:
        """Publish the step's command (and its record) — the policy's `decision`, or the
        owner's while a forced mode holds — and mark the ledger on success."""
        if self.sink is None:
            return False
        owner = None
        if self.owner is not None:
            try:
                owner = self.owner.wanted(decision.hour_start_utc, now_utc, decision)
            except StorageWriteError as error:  # the owner's decision could not be recorded
                self.storage.failed("ledger", error, "the step idles (storage_error)")
                return self._storage_idle(decision, now_utc, error).published
        return self._send(decision, owner, now_utc)

    def publish_owner(self, now_utc: float) -> bool:
        """Publish the owner's command for the step at `now_utc` if one is due and not out yet
        (a mode change, an expiry, a forced mode's new step — with or without a policy
        decision for the step). True when it published one."""
        if self.owner is None or self.sink is None:
            return False
        try:
            policy, owner = self.owner.due(now_utc)
        except StorageWriteError:
            return False  # the policy's tick idles the step for it (`_storage_idle`)
        if owner is None or self.ledger.owner_is_published(owner.decision_id):
            return False
        return self._send(policy, owner, now_utc)

    def _send(self, policy: Decision | None, owner: Decision | None, now_utc: float) -> bool:
        sent = owner or policy
        assert sent is not None and self.sink is not None
        ok = self.sink.publish_command(command_for(sent, now_utc))
        self.metrics.command_published(ok)
        if not ok:
            if not self._publish_failing:  # once until a publish succeeds again
                log.warning(
                    "could not publish the command %s (broker not connected or paho's queue "
                    "full); the next tick republishes it",
                    sent.decision_id,
                )
            self._publish_failing = True
            return False
        if self._publish_failing:
            log.info("commands are published again (%s)", sent.decision_id)
        self._publish_failing = False
        self._mark_published(policy, owner, now_utc)
        self.sink.publish_decision(decision_record(sent))
        return True

    def _mark_published(self, policy: Decision | None, owner: Decision | None, now: float) -> None:
        republish = "the command is republished at the next tick"
        if policy is not None:  # the step's command
            step = policy.hour_start_utc
            self.storage.attempt(
                "ledger", partial(self.ledger.mark_published, step, now), republish
            )
        if owner is not None and not self.ledger.owner_is_published(owner.decision_id):
            mark = partial(self.ledger.mark_owner_published, owner.decision_id, now)
            if self.storage.write("ledger", mark, republish):  # counted once it is marked
                self._owner_published(owner)

    def _owner_published(self, owner: Decision) -> None:
        """Count and log an owner's decision the ledger marked as published."""
        self.metrics.decision_counted(owner.action.wire_name, owner.reason)
        log.info(
            "owner's override for %s: %s (%s)",
            format_iso_utc(owner.hour_start_utc),
            owner.action.wire_name,
            owner.detail,
        )

    def _storage_idle(self, decision: Decision, now_utc: float, error: Exception) -> TickResult:
        """The ledger could not record the step's `decision` (or the owner's for it): idle
        the battery for the step instead (storage_guard.py; the guard counted and logged the
        failure), counted as one `storage_error` decision per step, and keep it to record."""
        step = decision.hour_start_utc
        idle = self._unrecorded.get(step)
        if idle is None:
            idle = storage_error_decision(decision, str(error))
            self._unrecorded[step] = idle
            self.metrics.decision_made(idle.action.wire_name, idle.reason, 0.0, now_utc)
        published = False
        if self.sink is not None:
            published = self.sink.publish_command(command_for(idle, now_utc))
            self.metrics.command_published(published)
            if published:
                self.sink.publish_decision(decision_record(idle))
        return TickResult(idle, published, new=True)

    def unrecorded(self, step_start_utc: int) -> Decision | None:
        """The storage-error idle published for a step the ledger has not recorded yet."""
        return self._unrecorded.get(step_start_utc)

    def record_unrecorded(self) -> None:
        """Record the storage-error idles the ledger could not take; the ones still failing
        stay for the next tick. A step with no decision of the policy's gets the idle as its
        decision; one whose policy's decision is recorded (the owner's could not be) gets it
        as an owner's decision, published, so the step's reward is booked for the idle the
        battery ran, not for a command it never got."""
        for step, idle in sorted(self._unrecorded.items()):
            if self.ledger.get(step) is None:
                write: Callable[[], object] = partial(self.ledger.record, idle)
            else:
                write = partial(self._record_owner_idle, idle)
            if not self.storage.write("ledger", write, "retried at the next tick"):
                return
            del self._unrecorded[step]

    def _record_owner_idle(self, idle: Decision) -> None:
        self.ledger.record_owner(idle)
        self.ledger.mark_owner_published(idle.decision_id, idle.decided_at_utc)
