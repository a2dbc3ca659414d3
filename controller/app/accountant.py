"""The loop's accountant: each step's reward once its hour's price is known, the running
mark-to-market P&L, and a past Chicago day judged against perfect foresight — the numbers the
metrics, the status and `rtp-battery report` show (docs/ARCHITECTURE.md, step 7).

It reads the ledger the loop writes and books into it; a reward it cannot write (a full disk)
is booked at a later tick (storage_guard.py).
"""

from __future__ import annotations

from datetime import timedelta
from functools import partial

from controller.app.home_meter import HomeMeter
from controller.app.ports import Metrics
from controller.app.report import day_hindsight_cents
from controller.app.storage_guard import StorageGuard
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.battery import BatterySpec, StepResult
from controller.core.cadence import Cadence
from controller.core.day_ahead import chicago_day, local_day_bounds_utc
from controller.core.home import HomeBattery, HomeRule
from controller.core.slots import SlotBattery
from controller.core.timestamps import HOUR_S, floor_hour
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore

__all__ = ["Accountant"]


class Accountant:
    """Rewards, P&L and hindsight for one ledger (see the module docstring); `owned`: an
    owner's mode may override steps, so a step's reward is for the command last published."""

    def __init__(
        self,
        ledger: Ledger,
        store: PriceStore,
        battery_spec: BatterySpec,
        metrics: Metrics,
        storage: StorageGuard,
        *,
        owned: bool,
        home: tuple[HomeRule, HomeMeter] | None = None,
    ) -> None:
        self.ledger = ledger
        self.store = store
        self.battery_spec = battery_spec
        self._batteries: dict[int, SlotBattery] = {}
        """The step battery of each step length the ledger holds (a day may mix cadences)."""
        self.metrics = metrics
        self.storage = storage
        self.owned = owned
        self.home = home
        """Behind the meter: the owner's rules and the meter whose intervals say what each
        step's command could do (core/home.py); a row waits until its interval is reported."""
        self._home_batteries: dict[int, HomeBattery] = {}
        self._hindsight_day_utc: int | None = None
        """The Chicago day whose hindsight the metrics hold (computed once per day)."""
        self._pnl_settled_hour: int | None = None
        """`update_pnl`'s last settled hour boundary (5min: eleven of twelve ticks skip)."""

    def update_pnl(
        self, hour_start: int, window: list[float | None], settled_until_utc: float | None = None
    ) -> None:
        """Fill in the rewards the hourly window now prices; export the running total.

        A row is one step of the core's step battery for its `slot_s` (core/slots.py; an
        hour's is `battery.step`) at its hour's billed mean, its stored energy marked at that
        mean (the hour's first step at the previous hour's), so a ledger's rewards add up as
        the offline rollout's profit does. Rows of the current hour wait
        until its mean is known, and with `settled_until_utc` (the `5min` cadence: now minus
        the publication delay and an hour) rows of an hour ending later wait too: a late print
        of it may still be on its way, and a reward is booked once — so the ledger is read
        only when another hour has settled.
        """
        if settled_until_utc is not None:
            settled_hour = floor_hour(int(settled_until_utc))
            if settled_hour == self._pnl_settled_hour:  # nothing settled since the last tick
                self.metrics.mark_to_market(self.ledger.total_reward_cents())
                return
            self._pnl_settled_hour = settled_hour
        n = len(window)
        first = hour_start - n * HOUR_S
        booked = False
        owner = self.owner_runs(first + HOUR_S, hour_start + HOUR_S)
        for past in self.ledger.unrewarded_since(first + HOUR_S):
            index = (past.hour_start_utc - first) // HOUR_S
            hour_end = first + (index + 1) * HOUR_S
            if index >= n or (settled_until_utc is not None and hour_end > settled_until_utc):
                break
            price, before = window[index], window[index - 1]
            if price is None or before is None or past.charge_kwh is None:
                continue
            ran = owner.get(past.hour_start_utc, past.action)  # the owner's, if overridden
            result = self._step(past.hour_start_utc, past.slot_s, past.charge_kwh, ran)
            if result is None:
                continue  # behind the meter: the step's interval is not reported yet
            before = before if past.hour_start_utc % HOUR_S == 0 else price
            reward_cents = step_reward_cents(
                self.battery_spec, past.charge_kwh, result, price, before
            )
            if not self.storage.write(
                "ledger",
                partial(self.ledger.set_reward, past.hour_start_utc, reward_cents),
                "the reward is booked at a later tick",
            ):
                break
            booked = True
        self.metrics.mark_to_market(self.ledger.total_reward_cents())
        if booked:
            self._day_hindsight(hour_start)

    def _step(
        self, step_start_utc: int, step_s: int, charge_kwh: float, action: Action
    ) -> StepResult | None:
        """What the step did: the step battery's move, or behind the meter the home battery's
        on the step's metered net load (None until the battery has reported it)."""
        if self.home is None:
            return self._battery(step_s).step(charge_kwh, action)
        rule, meter = self.home
        net_kwh = meter.net_of(step_start_utc + step_s)
        if net_kwh is None:
            return None
        if step_s not in self._home_batteries:
            self._home_batteries[step_s] = HomeBattery(self.battery_spec, rule, Cadence(step_s))
        return self._home_batteries[step_s].step(charge_kwh, action, net_kwh)

    def _battery(self, step_s: int) -> SlotBattery:
        """The step battery of a ledger row's step length (`battery.step` for an hour)."""
        if step_s not in self._batteries:
            self._batteries[step_s] = SlotBattery(self.battery_spec, Cadence(step_s))
        return self._batteries[step_s]

    def owner_runs(self, start_utc: int, end_utc: int) -> dict[int, Action]:
        """The action the battery was last told for each step the owner overrode (its reward
        is for that action)."""
        if not self.owned:
            return {}
        owner = self.ledger.owner_published_between(start_utc, end_utc)
        return {step: decision.action for step, decision in owner.items()}

    def _day_hindsight(self, hour_start: int) -> None:
        """Once the previous Chicago day's steps are all rewarded: its P&L next to what
        perfect foresight would have earned from its first charge (report.day_hindsight_cents).
        Called only when rewards were booked: only then can a day have become whole."""
        day_start, day_end = local_day_bounds_utc(chicago_day(hour_start) - timedelta(days=1))
        if self._hindsight_day_utc == day_start:
            return
        home = None
        if self.home is not None:
            home = (self.home[0], self.home[1].net_before)
        best = day_hindsight_cents(
            self.ledger, self.store, self.battery_spec, day_start, day_end, home=home
        )
        if best is None:
            return  # only whole, priced days are judged, once their last hours have settled
        pnl = self.ledger.reward_cents_between(day_start, day_end)
        self.metrics.day_result(day_start, pnl, best)
        self._hindsight_day_utc = day_start
