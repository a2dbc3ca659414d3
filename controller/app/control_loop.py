"""`ControlLoop.tick(now_utc)`: the whole hourly decision, given the time.

For the hour starting at `now` (floored to the hour):
1. if the hour is already decided, republish that very command (same decision_id) and stop;
2. refresh prices: the live feed, plus a `datestart/dateend` backfill when the 48-hour window
   has holes older than the live feed covers, and — for profiles that observe them — the
   day-ahead prices the decision may know (today's; tomorrow's from 17:00 Chicago); fetch
   failures are counted, logged once and otherwise survived;
3. if the window (or the published day-ahead prices) is still incomplete, or any guardrail
   (stale prices, no fresh battery state) would idle, and the decide-by deadline has not
   passed, return "pending" (the scheduler retries within the hour);
4. decide with the core (guardrails, observation, policy), record in the ledger (first
   decision wins), publish retained/QoS 1, mark published.

Its parts: `price_refresh.PriceRefresher` fetches and stores the prices (step 2),
`accountant.Accountant` books the rewards and the P&L, `storage_guard.StorageGuard` keeps a
full disk from stopping control. The clock is never read here: the scheduler or the replay
passes `now`, and on the system clock the daemon injects `wall_clock` so that a decision is
stamped when it is taken.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from functools import partial

import numpy as np
from numpy.typing import NDArray

from controller.app.accountant import Accountant
from controller.app.owner_override import OwnerOverride
from controller.app.ports import (
    BatteryStateSource,
    CommandSink,
    Metrics,
    Policy,
    PriceSource,
)
from controller.app.price_refresh import DayAheadFeed, PriceRefresher
from controller.app.storage_guard import StorageGuard
from controller.core.decision import Decision, decide, storage_error_decision
from controller.core.guardrails import GUARDRAIL_REASONS, GuardrailLimits
from controller.core.observation import ObservationBuilder
from controller.core.profiles import Profile
from controller.core.timestamps import HOUR_S, floor_hour, format_iso_utc
from controller.errors import StorageWriteError
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore
from controller.wire.messages import BatteryCommand

__all__ = ["ControlLoop", "DayAheadFeed", "TickResult", "command_for", "decision_record"]

log = logging.getLogger(__name__)
STEP_OVER = "the step ended while its inputs were fetched: nothing decided for it"


@dataclass(frozen=True)
class TickResult:
    """What a tick did: a decision (new or republished), or pending with the reason."""

    decision: Decision | None
    published: bool
    new: bool
    pending_detail: str = ""


def _utc(moment: datetime) -> datetime:
    return datetime.fromtimestamp(moment.timestamp(), tz=UTC)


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


class ControlLoop:
    """Wires the ports together around the pure core."""

    def __init__(
        self,
        *,
        site_id: str,
        profile: Profile,
        policy: Policy,
        prices: PriceSource,
        store: PriceStore,
        ledger: Ledger,
        sink: CommandSink | None,
        battery_state: BatteryStateSource,
        metrics: Metrics,
        limits: GuardrailLimits,
        decide_by_s: float,
        day_ahead: DayAheadFeed | None = None,
        owner: OwnerOverride | None = None,
    ) -> None:
        self.site_id = site_id
        self.owner = owner
        """The owner's mode (owner_override.py); None: the policy's command is always sent."""
        self.profile = profile
        self.policy = policy
        self.prices = prices
        self.store = store
        self.ledger = ledger
        self.sink = sink
        self.battery_state = battery_state
        self.metrics = metrics
        self.limits = limits
        self.decide_by_s = decide_by_s
        self.day_ahead = day_ahead
        self.builder = ObservationBuilder(profile.observation, profile.battery)
        self._policy_lock = threading.Lock()
        self._publish_failing = False
        """A command publish failed and no publish has succeeded since (logged once)."""
        self.storage = StorageGuard(metrics)
        self.refresher = PriceRefresher(
            prices, store, day_ahead, metrics, self.storage, profile.observation.n_prices
        )
        """Every price fetch of a tick (price_refresh.py)."""
        self.accountant = Accountant(
            ledger, store, profile.battery, metrics, self.storage, owned=owner is not None
        )
        """The rewards, the P&L and the day's hindsight (accountant.py)."""
        self._unrecorded: dict[int, Decision] = {}
        """Steps idled because the ledger could not record their decision (storage_guard.py),
        by step start: recorded at the next tick that can write the ledger."""
        self.wall_clock: Callable[[], float] | None = None
        """Set by the daemon on the system clock: a decision is stamped when it is taken, not
        when its tick began (the fetches before it may take up to `comed.tick_deadline_s`).
        None (replay, tests): the tick's `now` is the decision's time."""

    def decision_time(self, now_utc: float) -> float:
        """When a decision being taken now is stamped (see `wall_clock`)."""
        return now_utc if self.wall_clock is None else max(now_utc, self.wall_clock())

    @property
    def day_ahead_until_utc(self) -> float | None:
        """End of the replayed day-ahead series (the replay says so); None live."""
        return self.refresher.day_ahead_until_utc

    @day_ahead_until_utc.setter
    def day_ahead_until_utc(self, until_utc: float | None) -> None:
        self.refresher.day_ahead_until_utc = until_utc

    def refresh_prices(self, hour_start: int, now_utc: float) -> list[float | None]:
        """The step's hourly window, fetched as needed (PriceRefresher.refresh_prices)."""
        return self.refresher.refresh_prices(hour_start, now_utc)

    def refresh_day_ahead(self, hour_start: int, now_utc: float) -> NDArray[np.float64] | None:
        """The step's day-ahead window (PriceRefresher.refresh_day_ahead)."""
        return self.refresher.refresh_day_ahead(hour_start, now_utc)

    def day_ahead_complete(self, hour_start: int, day_ahead: NDArray[np.float64]) -> bool:
        """Every published day-ahead hour is there (PriceRefresher.day_ahead_complete)."""
        return self.refresher.day_ahead_complete(hour_start, day_ahead)

    def replace_policy(self, policy: Policy) -> str:
        """Swap the model between ticks (SIGHUP reload); returns the old model id.

        A tick holds the lock while it decides, so one decision never mixes two models.
        """
        with self._policy_lock:
            old, self.policy = self.policy.model_id, policy
        return old

    def update_pnl(
        self, hour_start: int, window: list[float | None], settled_until_utc: float | None = None
    ) -> None:
        """Book the rewards the window now prices (Accountant.update_pnl)."""
        self.accountant.update_pnl(hour_start, window, settled_until_utc)

    # -- the tick ---------------------------------------------------------------------------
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
        republish = "the command is republished at the next tick"
        if policy is not None:  # the step's command
            step = policy.hour_start_utc
            self.storage.attempt(
                "ledger", partial(self.ledger.mark_published, step, now_utc), republish
            )
        if owner is not None and not self.ledger.owner_is_published(owner.decision_id):
            mark = partial(self.ledger.mark_owner_published, owner.decision_id, now_utc)
            if self.storage.write("ledger", mark, republish):  # counted once it is marked
                self._owner_published(owner)
        self.sink.publish_decision(decision_record(sent))
        return True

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

    def tick(self, now: datetime, *, charge_kwh_override: float | None = None) -> TickResult:
        """Decide (or republish) the command for the hour containing `now`."""
        started = time.monotonic()
        now_utc = _utc(now).timestamp()
        hour_start = floor_hour(int(now_utc))
        self.record_unrecorded()
        existing = self.ledger.get(hour_start)
        if existing is not None:
            return TickResult(existing, self.publish(existing, now_utc), new=False)
        window = self.refresh_prices(hour_start, now_utc)
        self.update_pnl(hour_start, window)
        complete = all(p is not None for p in window)
        day_ahead = (
            self.refresh_day_ahead(hour_start, now_utc)
            if self.profile.observation.needs_day_ahead
            else None
        )
        waiting = "" if complete else f"{sum(p is None for p in window)} hour(s) incomplete"
        if day_ahead is not None and not self.day_ahead_complete(hour_start, day_ahead):
            waiting = waiting or "day-ahead prices not published yet"
        now_utc = self.decision_time(now_utc)
        if now_utc >= hour_start + HOUR_S:
            return TickResult(None, False, new=False, pending_detail=STEP_OVER)
        if waiting and now_utc < hour_start + self.decide_by_s:
            return TickResult(None, False, new=False, pending_detail=f"{waiting}; retrying")
        charge, as_of = self.battery_inputs(now_utc, charge_kwh_override)

        with self._policy_lock:
            decision = self._decide(hour_start, now_utc, window, charge, as_of, day_ahead)
        return self.commit(decision, now_utc, hour_start + self.decide_by_s, started)

    def battery_inputs(
        self, now_utc: float, charge_kwh_override: float | None
    ) -> tuple[float | None, float | None]:
        """The charge a decision uses and when it was measured (an override — `decide-once
        --charge-kwh` — counts as measured now); exported as metrics."""
        charge: float | None
        as_of: float | None
        if charge_kwh_override is not None:
            charge, as_of = charge_kwh_override, now_utc
        else:
            state = self.battery_state.latest_state()
            charge = None if state is None else state.charge_kwh
            as_of = None if state is None else state.as_of_utc.timestamp()
        self.metrics.battery_charge(charge, as_of)
        return charge, as_of

    def commit(
        self, decision: Decision, now_utc: float, decide_by_utc: float, started: float
    ) -> TickResult:
        """Record, publish and count a decision — the end of an hourly and of a slot tick.

        A guardrail idle before `decide_by_utc` is not the step's decision: the input it lacks
        (a battery state, a print) may still arrive, and the first decision recorded wins the
        step, so it is pending instead. `started` is the tick's monotonic start (latency).
        """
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

    def _decide(
        self,
        hour_start: int,
        now_utc: float,
        window: list[float | None],
        charge_kwh: float | None,
        as_of_utc: float | None,
        day_ahead: NDArray[np.float64] | None,
    ) -> Decision:
        """The core's decision on these inputs with the current model."""
        return decide(
            site_id=self.site_id,
            hour_start_utc=hour_start,
            now_utc=now_utc,
            window_cents_per_kwh=window,
            newest_print_utc=self.store.newest_print_utc(),
            charge_kwh=charge_kwh,
            battery_as_of_utc=as_of_utc,
            observation=self.builder,
            policy=self.policy.decide,
            model_id=self.policy.model_id,
            limits=self.limits,
            day_ahead_cents_per_kwh=day_ahead,
        )

    def needs_tick(self, now: datetime) -> bool:
        """False once the current hour is decided and published (retries can skip) and no
        owner's command is due."""
        hour_start = floor_hour(int(_utc(now).timestamp()))
        return not self.ledger.is_published(hour_start) or self.owner_pending(now)

    def owner_pending(self, now: datetime) -> bool:
        """An owner's command for the current step is due and not published yet."""
        return self.owner is not None and self.owner.pending(_utc(now).timestamp())
