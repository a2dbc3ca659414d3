"""`SlotLoop.tick(now)`: the `5min` cadence — one decision per 5-minute slot.

For the slot containing `now`:
1. if the slot is decided, republish that command (same decision_id) and stop;
2. refresh prints and day-ahead prices through the hourly loop's adapters, and fill in the
   rewards of the slots whose hour has settled (`Accountant.update_pnl`);
3. read the slot's inputs from the stores (`slot_inputs.live_market`, the offline code's
   `IntraHourMarket` and `SlotView`) and decide with `core.slot_decision.decide_slot`;
4. a guardrail idle before `slot_decide_by_s` is pending (the next tick retries); otherwise
   record in the ledger (first decision wins), publish, count — `ControlLoop.commit`, the
   hourly tick's own end.

The daemon builds it for a `5min` profile (`daemon.build`), and its scheduler fires every
minute at the decision delay (`scheduler.hourly_trigger`); docs/ARCHITECTURE.md traces a slot.
"""

from __future__ import annotations

import time
from datetime import datetime

from controller.app.control_loop import STEP_OVER, ControlLoop, TickResult, _utc
from controller.app.slot_inputs import HISTORY_HOURS, live_market
from controller.core.intra_hour import SlotView
from controller.core.slot_decision import decide_slot
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.slots import SLOT_S, SlotTiming
from controller.core.timestamps import HOUR_S, floor_hour


class SlotLoop:
    """The 5-minute cadence on the hourly loop's adapters (stores, sources, sink, ledger)."""

    def __init__(self, hourly: ControlLoop, timing: SlotTiming, decide_by_s: float) -> None:
        spec = hourly.profile.slot_observation
        if spec is None:
            raise ValueError(f"profile {hourly.profile.name} decides hours, not slots")
        self.hourly = hourly
        self.timing = timing
        self.decide_by_s = decide_by_s
        self.builder = SlotObservationBuilder(spec, hourly.profile.battery)
        """One builder for the daemon's life: its slot DP is built once, and its plan of the
        later hours is reused by the hour's twelve slots (core/nowcast.py)."""
        self._day_ahead_ready_hour: int | None = None
        """The hour whose published day-ahead window is complete in the store: its other
        slots need no day-ahead refresh (the window is cut at the hour's start)."""

    def _settled_until_utc(self, now_utc: float) -> float:
        """Hours ending by this instant have settled: their rewards can be booked.

        A full hour after an hour's last print was due, every late print of it has had the
        next hour's polls to arrive — if those polls got through. So the bound is also an hour
        before the newest print the store holds: while ComEd is unreachable nothing settles,
        and an hour whose last prints the outage kept away is booked at its full mean once
        the feed is back (the poll asks again from the newest stored print's hour), not at
        the mean of the prints that happened to arrive, once and for good.
        """
        settled = now_utc - self.timing.publication_delay_s - HOUR_S
        newest = self.hourly.store.newest_print_utc()
        return settled if newest is None else min(settled, newest - HOUR_S)  # None: no prices

    def tick(self, now: datetime, *, charge_kwh_override: float | None = None) -> TickResult:
        """Decide (or republish) the command for the slot containing `now`."""
        started = time.monotonic()
        loop = self.hourly
        now_utc = _utc(now).timestamp()
        slot_start = int(now_utc) - int(now_utc) % SLOT_S
        hour_start = floor_hour(slot_start)
        loop.record_unrecorded()
        existing = loop.ledger.get(slot_start)
        if existing is not None:
            return TickResult(existing, loop.publish(existing, now_utc), new=False)
        window = loop.refresh_prices(hour_start, now_utc)
        loop.update_pnl(hour_start, window, self._settled_until_utc(now_utc))
        if loop.day_ahead is not None and self._day_ahead_ready_hour != hour_start:
            day_ahead = loop.refresh_day_ahead(hour_start, now_utc)
            if day_ahead is not None and loop.day_ahead_complete(hour_start, day_ahead):
                self._day_ahead_ready_hour = hour_start  # the hour's window cannot change now
        market = live_market(
            loop.store, None if loop.day_ahead is None else loop.day_ahead.store, hour_start, window
        )
        slot = (slot_start - hour_start) // SLOT_S
        view = SlotView(market, HISTORY_HOURS, slot, self.timing.latency_prints)
        now_utc = loop.decision_time(now_utc)  # the fetches took time: decided now
        if now_utc >= slot_start + SLOT_S:
            return TickResult(None, False, new=False, pending_detail=STEP_OVER)
        charge, as_of = loop.battery_inputs(now_utc, charge_kwh_override)
        with loop._policy_lock:
            decision = decide_slot(
                site_id=loop.site_id,
                view=view,
                now_utc=now_utc,
                newest_print_utc=loop.store.newest_print_utc(),
                charge_kwh=charge,
                battery_as_of_utc=as_of,
                builder=self.builder,
                policy=loop.policy.decide,
                model_id=loop.policy.model_id,
                limits=loop.limits,
                timing=self.timing,
            )
        return loop.commit(decision, now_utc, slot_start + self.decide_by_s, started)
