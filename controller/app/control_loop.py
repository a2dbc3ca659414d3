"""`ControlLoop.tick(now)`: one step's decision, given the time — at every cadence.

The profile's cadence (core/cadence.py) says how long a step is; for the step containing `now`:
1. if the step is already decided, republish that very command (same decision_id) and stop;
2. gather the step's inputs (steps.py): the hourly cadence's 48-hour window (+ day-ahead
   prices), or a step inside the hour's view of the hour's prints — both refresh prices
   through `price_refresh.PriceRefresher` (fetch failures are counted, logged once and
   otherwise survived) and book rewards through `accountant.Accountant`;
3. if inputs are still missing and the step's decide-by has not passed, return "pending" (the
   scheduler retries within the step); a step that ended during its own fetches gets nothing;
4. decide with the core (guardrails, observation, policy) and end the step through
   `publisher.Publisher`: record in the ledger (first decision wins), publish retained/QoS 1,
   count. A full disk idles the step (storage_guard.py).

The clock is never read here: the scheduler or the replay passes `now`, and on the system
clock the daemon injects `wall_clock` so that a decision is stamped when it is taken.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime

from controller.app.accountant import Accountant
from controller.app.home_meter import HomeMeter
from controller.app.owner_override import OwnerOverride
from controller.app.ports import (
    BatteryStateSource,
    CommandSink,
    Metrics,
    Policy,
    PriceSource,
)
from controller.app.price_refresh import DayAheadFeed, PriceRefresher
from controller.app.publisher import Publisher, TickResult
from controller.app.steps import DecisionInputs, HourPrints, HourWindow, StepInputs
from controller.app.storage_guard import StorageGuard
from controller.core.decision import Decision
from controller.core.guardrails import GuardrailLimits
from controller.core.profiles import Profile
from controller.core.slots import DEFAULT_TIMING, SlotTiming
from controller.stores.home_energy import HomeEnergyStore
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore

__all__ = ["ControlLoop", "DayAheadFeed", "TickResult"]

STEP_OVER = "the step ended while its inputs were fetched: nothing decided for it"


def _utc(moment: datetime) -> datetime:
    return datetime.fromtimestamp(moment.timestamp(), tz=UTC)


class ControlLoop:
    """Wires the ports together around the pure core, one step of the profile's cadence at
    a time (see the module docstring)."""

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
        timing: SlotTiming = DEFAULT_TIMING,
        home: HomeEnergyStore | None = None,
    ) -> None:
        self.site_id = site_id
        self.owner = owner
        """The owner's mode (owner_override.py); None: the policy's command is always sent."""
        self.profile = profile
        self.cadence = profile.cadence
        self.policy = policy
        self.store = store
        self.ledger = ledger
        self.battery_state = battery_state
        self.metrics = metrics
        self.limits = limits
        self.day_ahead = day_ahead
        self.decide_by_s = decide_by_s
        """How long into a step a missing input keeps it pending (then the guardrail idles)."""
        self._policy_lock = threading.Lock()
        self.storage = StorageGuard(metrics)
        self.refresher = PriceRefresher(
            prices, store, day_ahead, metrics, self.storage, profile.observation.n_prices
        )
        """Every price fetch of a tick (price_refresh.py)."""
        self.home = None if home is None else HomeMeter(battery_state, home, self.storage, metrics)
        """The home's metered load behind the meter (home_meter.py); None: nothing there."""
        self.accountant = self._accountant(owned=owner is not None)
        """The rewards, the P&L and the day's hindsight (accountant.py)."""
        self.publisher = Publisher(ledger, sink, metrics, self.storage, owner)
        """The end of each step: ledger, command, counts (publisher.py)."""
        self.inputs: StepInputs = (
            HourPrints(profile, self.refresher, self.accountant, store, timing, self.home)
            if self.cadence.decides_inside_the_hour
            else HourWindow(profile, self.refresher, self.accountant, store)
        )
        """How this cadence gathers a step's inputs (steps.py)."""
        self.wall_clock: Callable[[], float] | None = None
        """Set by the daemon on the system clock: a decision is stamped when it is taken, not
        when its tick began (the fetches before it may take up to the source's tick deadline,
        `comed.tick_deadline_s`). None (replay, tests): the tick's `now` is the decision's
        time."""

    def _accountant(self, *, owned: bool) -> Accountant:
        """The rewards, the P&L and the day's hindsight (accountant.py), behind the meter on
        the home's metered load."""
        rule = self.profile.home
        home = None if self.home is None or rule is None else (rule, self.home)
        return Accountant(
            self.ledger,
            self.store,
            self.profile.battery,
            self.metrics,
            self.storage,
            owned=owned,
            home=home,
        )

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

    def replace_policy(self, policy: Policy) -> str:
        """Swap the model between ticks (SIGHUP reload); returns the old model id.

        A tick holds the lock while it decides, so one decision never mixes two models.
        """
        with self._policy_lock:
            old, self.policy = self.policy.model_id, policy
        return old

    def tick(self, now: datetime, *, charge_kwh_override: float | None = None) -> TickResult:
        """Decide (or republish) the command for the step containing `now`."""
        started = time.monotonic()
        now_utc = _utc(now).timestamp()
        step_start = self.cadence.step_start_utc(now_utc)
        self.publisher.record_unrecorded()
        existing = self.ledger.get(step_start)
        if existing is not None:
            return TickResult(existing, self.publisher.publish(existing, now_utc), new=False)
        gathered = self.inputs.gather(step_start, now_utc)
        now_utc = self.decision_time(now_utc)  # the fetches took time: decided now
        if now_utc >= step_start + self.cadence.step_s:
            return TickResult(None, False, new=False, pending_detail=STEP_OVER)
        decide_by_utc = step_start + self.decide_by_s
        if gathered.waiting and now_utc < decide_by_utc:
            return TickResult(
                None, False, new=False, pending_detail=f"{gathered.waiting}; retrying"
            )
        charge, as_of = self.battery_inputs(now_utc, charge_kwh_override)
        with self._policy_lock:
            inputs = DecisionInputs(self.site_id, now_utc, charge, as_of, self.policy, self.limits)
            decision = gathered.decide(inputs)
        return self.publisher.commit(decision, now_utc, decide_by_utc, started)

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

    def publish_owner(self, now_utc: float) -> bool:
        """Publish the owner's command for the step at `now_utc` if one is due (a mode change,
        an expiry, a forced mode's new step); True when it published one (publisher.py)."""
        return self.publisher.publish_owner(now_utc)

    def unrecorded(self, step_start_utc: int) -> Decision | None:
        """The storage-error idle published for a step the ledger has not recorded yet."""
        return self.publisher.unrecorded(step_start_utc)

    def step_start_utc(self, now: datetime) -> int:
        """Start of the step containing `now`."""
        return self.cadence.step_start_utc(now.timestamp())

    def needs_tick(self, now: datetime) -> bool:
        """False once the current step is decided and published (retries can skip) and no
        owner's command is due."""
        return not self.ledger.is_published(self.step_start_utc(now)) or self.owner_pending(now)

    def owner_pending(self, now: datetime) -> bool:
        """An owner's command for the current step is due and not published yet."""
        return self.owner is not None and self.owner.pending(_utc(now).timestamp())
