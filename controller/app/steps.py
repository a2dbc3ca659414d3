"""How a step's inputs are gathered: the one part of the loop that differs by cadence.

The loop (control_loop.py) asks its profile's cadence (core/cadence.py) for a step, then one of
these for what the step's decision sees, and does the rest the same way for every cadence:

- `HourWindow` (the hourly cadence): the 48 complete hourly means, and the published day-ahead
  prices for profiles that observe them; while either is incomplete the step waits (pending)
  until its decide-by. The core decides with `core.decision.decide`.
- `HourPrints` (a step inside the hour: 5 or 15 minutes): the live market of the hour's prints
  as the offline code sees it (`slot_inputs.live_market` → `IntraHourMarket` and `SlotView`),
  decided at once with `core.slot_decision.decide_slot`; rewards are booked only for settled
  hours. The daemon builds the same views the trainer and the offline evaluation build.

Both refresh prices through the loop's `PriceRefresher` and book rewards through its
`Accountant`; both return a `Gathered`: what is still missing, and how to decide on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from controller.app.accountant import Accountant
from controller.app.home_meter import HomeMeter
from controller.app.ports import Policy
from controller.app.price_refresh import PriceRefresher
from controller.app.slot_inputs import live_market
from controller.core.decision import Decision, decide
from controller.core.deviation_model import DeviationModel
from controller.core.guardrails import GuardrailLimits
from controller.core.intra_hour import SlotView
from controller.core.observation import ObservationBuilder
from controller.core.profiles import Profile
from controller.core.slot_decision import decide_slot
from controller.core.slot_observation import HISTORY_HOURS, SlotObservationBuilder
from controller.core.slots import SlotTiming
from controller.core.timestamps import HOUR_S, floor_hour
from controller.stores.prices import PriceStore

__all__ = ["DecisionInputs", "Gathered", "HourPrints", "HourWindow", "StepInputs"]


@dataclass(frozen=True)
class DecisionInputs:
    """What every cadence's decision takes besides its prices: taken when it is decided."""

    site_id: str
    now_utc: float
    charge_kwh: float | None
    battery_as_of_utc: float | None
    policy: Policy
    limits: GuardrailLimits


@dataclass(frozen=True)
class Gathered:
    """A step's inputs: what is still missing ("" = nothing), and the core's decision on them."""

    waiting: str
    decide: Callable[[DecisionInputs], Decision]


class StepInputs(Protocol):
    """How one cadence gathers a step's inputs (fetching, booking rewards on the way)."""

    def gather(self, step_start_utc: int, now_utc: float) -> Gathered:
        """The step's inputs as known at `now_utc`."""


class HourWindow:
    """The hourly cadence: the 48-hour window of complete means (+ the day-ahead prices)."""

    def __init__(
        self, profile: Profile, refresher: PriceRefresher, accountant: Accountant, store: PriceStore
    ) -> None:
        self.profile = profile
        self.refresher = refresher
        self.accountant = accountant
        self.store = store
        self.builder = ObservationBuilder(profile.observation, profile.battery)

    def gather(self, step_start_utc: int, now_utc: float) -> Gathered:
        """Refresh, book the rewards the window prices, and say what is still missing."""
        window = self.refresher.refresh_prices(step_start_utc, now_utc)
        self.accountant.update_pnl(step_start_utc, window)
        day_ahead = None
        if self.profile.observation.needs_day_ahead:
            day_ahead = self.refresher.refresh_day_ahead(step_start_utc, now_utc)
        missing = sum(p is None for p in window)
        waiting = f"{missing} hour(s) incomplete" if missing else ""
        if day_ahead is not None and not self.refresher.day_ahead_complete(
            step_start_utc, day_ahead
        ):
            waiting = waiting or "day-ahead prices not published yet"

        def decide_hour(inputs: DecisionInputs) -> Decision:
            return decide(
                site_id=inputs.site_id,
                hour_start_utc=step_start_utc,
                now_utc=inputs.now_utc,
                window_cents_per_kwh=window,
                newest_print_utc=self.store.newest_print_utc(),
                charge_kwh=inputs.charge_kwh,
                battery_as_of_utc=inputs.battery_as_of_utc,
                observation=self.builder,
                policy=inputs.policy.decide,
                model_id=inputs.policy.model_id,
                limits=inputs.limits,
                day_ahead_cents_per_kwh=day_ahead,
            )

        return Gathered(waiting, decide_hour)


class HourPrints:
    """A step inside the hour: the hour's prints as the offline code sees them."""

    def __init__(
        self,
        profile: Profile,
        refresher: PriceRefresher,
        accountant: Accountant,
        store: PriceStore,
        timing: SlotTiming,
        home: HomeMeter | None = None,
    ) -> None:
        spec = profile.slot_observation
        if spec is None:
            raise ValueError(f"profile {profile.name} decides hours, not steps inside them")
        self.cadence = profile.cadence
        self.refresher = refresher
        self.accountant = accountant
        self.store = store
        self.timing = timing
        self.profile = profile
        self.home = home
        """The home's metered load, for a profile behind the meter (home_meter.py)."""
        if (home is None) != (profile.home is None):
            raise ValueError(f"profile {profile.name}: a home profile decides on a home meter")
        self._builder: tuple[DeviationModel | None, SlotObservationBuilder] | None = None
        self._day_ahead_ready_hour: int | None = None
        """The hour whose published day-ahead window is complete in the store: its other
        steps need no day-ahead refresh (the window is cut at the hour's start)."""

    def builder(self, policy: Policy) -> SlotObservationBuilder:
        """One builder per served model: its step DP is built once, and its plan of the later
        hours (core/nowcast.py) or its stochastic DP's solve (core/sdp.py) serves the hour's
        steps; a reload whose bundle has another deviation model gets a new one."""
        model = policy.deviation_model
        if self._builder is None or self._builder[0] is not model:
            spec = self.profile.slot_observation
            assert spec is not None  # checked in __init__
            built = SlotObservationBuilder(
                spec, self.profile.battery, self.cadence, model, home_rule=self.profile.home
            )
            self._builder = (model, built)
        return self._builder[1]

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
        newest = self.store.newest_print_utc()
        return settled if newest is None else min(settled, newest - HOUR_S)  # None: no prices

    def _refresh_day_ahead(self, hour_start: int, now_utc: float) -> None:
        if self.refresher.day_ahead is None or self._day_ahead_ready_hour == hour_start:
            return
        day_ahead = self.refresher.refresh_day_ahead(hour_start, now_utc)
        if day_ahead is not None and self.refresher.day_ahead_complete(hour_start, day_ahead):
            self._day_ahead_ready_hour = hour_start  # the hour's window cannot change now

    def gather(self, step_start_utc: int, now_utc: float) -> Gathered:
        """Refresh, book the settled hours, and build the step's view (never waiting: a
        missing input is the guardrail's idle, pending until the step's decide-by)."""
        hour_start = floor_hour(step_start_utc)
        window = self.refresher.refresh_prices(hour_start, now_utc)
        self.accountant.update_pnl(hour_start, window, self._settled_until_utc(now_utc))
        self._refresh_day_ahead(hour_start, now_utc)
        feed = self.refresher.day_ahead
        market = live_market(self.store, None if feed is None else feed.store, hour_start, window)
        position = self.cadence.print_position(step_start_utc)
        view = SlotView(market, HISTORY_HOURS, position, self.timing.latency_prints)
        known_net = None
        if self.home is not None:
            self.home.refresh(now_utc)
            known_net = self.home.known_net(step_start_utc)

        def decide_step(inputs: DecisionInputs) -> Decision:
            return decide_slot(
                site_id=inputs.site_id,
                view=view,
                now_utc=inputs.now_utc,
                newest_print_utc=self.store.newest_print_utc(),
                charge_kwh=inputs.charge_kwh,
                battery_as_of_utc=inputs.battery_as_of_utc,
                builder=self.builder(inputs.policy),
                policy=inputs.policy.decide,
                model_id=inputs.policy.model_id,
                limits=inputs.limits,
                timing=self.timing,
                cadence=self.cadence,
                known_net_kwh=known_net,
            )

        return Gathered("", decide_step)
