"""Building the daemon's parts from the settings: the loop at the served profile's cadence,
its stores, the MQTT session and battery link, the price source, the policy and the metrics —
all through the registry (controller/registry.py). See docs/ARCHITECTURE.md."""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from controller.adapters.mqtt.session import MqttSession
from controller.app.control_loop import ControlLoop, DayAheadFeed, TickResult
from controller.app.owner_override import OwnerOverride
from controller.app.ports import BatteryLink, MarketPrices
from controller.app.status import StatusSources, controller_status, publish_status
from controller.core.guardrails import GuardrailLimits, battery_state_problem
from controller.core.home import ARBITRAGE_RULE
from controller.core.prints import PricePoint
from controller.core.profiles import Profile, get_profile, require_live, with_reserve
from controller.core.timestamps import HOUR_S, format_iso_utc
from controller.errors import ModelBundleError
from controller.registry import (
    PRICE_SOURCES,
    LinkHooks,
    controller_metrics,
    load_policy,
    mqtt_session,
    price_store,
)
from controller.settings import ControllerSettings
from controller.stores.client_id import install_client_id
from controller.stores.day_ahead import DayAheadStore
from controller.stores.home_energy import HomeEnergyStore
from controller.stores.ledger import Ledger
from controller.stores.owner_mode import OwnerModeFile
from controller.stores.prices import PriceStore
from controller.wire.messages import BatteryState, SimClock

if TYPE_CHECKING:  # built by the registry; named here for the annotations
    from controller.adapters.prometheus.metrics import ControllerMetrics

__all__ = ["Parts", "build", "served_profile"]

log = logging.getLogger(__name__)
HOME_ENERGY_FILE = "home_energy.sqlite3"
"""The home's metered intervals, for a profile behind the meter (stores/home_energy.py)."""


class DroppedPrints:
    """Counts and logs each implausible print once (the live feed repeats a print for 24 h)."""

    def __init__(self, metrics: ControllerMetrics) -> None:
        self.metrics = metrics
        self._seen: set[int] = set()

    def report(self, points: list[PricePoint]) -> None:
        """Called by the ComEd client with the prints it dropped from one response."""
        new = [p for p in points if p.millis_utc not in self._seen]
        if not new:
            return
        newest_ms = max(p.millis_utc for p in points)
        self._seen = {m for m in self._seen if m > newest_ms - 2 * 24 * HOUR_S * 1000}
        for point in new:
            self._seen.add(point.millis_utc)
            self.metrics.print_dropped()
            log.warning(
                "dropped an implausible ComEd print: %r ¢/kWh at millisUTC %d (its hour is "
                "complete only with >= the configured prints of 12)",
                point.price_cents_per_kwh,
                point.millis_utc,
            )


def state_check(
    profile: Profile, settings: ControllerSettings, clock: Callable[[], float] | None
) -> Callable[[BatteryState], str | None]:
    """The battery-state check against the profile's battery (see core/guardrails.py).

    With the system clock a state stamped in the future is refused on receipt, and so is one
    older than the newest accepted (a delayed or replayed message must not roll the charge
    back); the replay's simulated clock lags the state it publishes and a new replay may start
    earlier than the last, so there the decision-time guardrail checks.
    """
    tolerance = settings.battery.spec_tolerance_percent / 100
    newest_as_of_utc = [-math.inf]

    def check(state: BatteryState) -> str | None:
        problem = _battery_problem(state)
        as_of_utc = state.as_of_utc.timestamp()
        if problem is None and clock is not None:
            if as_of_utc < newest_as_of_utc[0]:
                return (
                    f"as_of_utc {format_iso_utc(int(as_of_utc))} is older than the newest "
                    f"state accepted ({format_iso_utc(int(newest_as_of_utc[0]))})"
                )
            newest_as_of_utc[0] = as_of_utc
        return problem

    def _battery_problem(state: BatteryState) -> str | None:
        return battery_state_problem(
            state.charge_kwh,
            state.capacity_kwh,
            state.max_energy_per_hour_kwh,
            profile.battery,
            tolerance,
            None if clock is None else state.as_of_utc.timestamp() - clock(),
            settings.guardrails.max_battery_state_future_s,
        )

    return check


class NoBatteryState:
    """Battery state source for dry runs: nothing is known."""

    def latest_state(self) -> BatteryState | None:
        """Always unknown."""
        return None


@dataclass
class Parts:
    """Everything built from the settings."""

    loop: ControlLoop
    metrics: ControllerMetrics
    session: MqttSession | None
    link: BatteryLink | None
    store: PriceStore
    ledger: Ledger
    prices: MarketPrices
    day_ahead_store: DayAheadStore | None = None

    def tick(
        self, now: datetime, budget_s: float | None, charge_kwh_override: float | None = None
    ) -> TickResult:
        """One tick with the price source's requests sharing `budget_s` (None: no deadline)."""
        self.prices.begin_tick(budget_s)
        return self.loop.tick(now, charge_kwh_override=charge_kwh_override)

    def publish_status(self, now: datetime) -> None:
        """The retained `…/controller/status` (controller/app/status.py) as of `now`: the prices
        in the store, the current step's command in the ledger (the owner's while a forced
        mode holds), the battery's last state."""
        assert self.session is not None and self.link is not None
        step = self.loop.step_start_utc(now)
        # a storage-error idle the ledger could not record yet (what the battery runs), else
        # the owner's if forced, else the policy's
        decision = self.loop.unrecorded(step) or self.ledger.effective(step)
        state = self.link.latest_state()
        status = controller_status(self.status_sources(), decision, state, now.timestamp())
        publish_status(self.session, status)

    def status_sources(self) -> StatusSources:
        """What the status reads, from the parts (not through the loop)."""
        return StatusSources(
            self.store,
            self.day_ahead_store,
            self.ledger,
            self.loop.owner,
            self.loop.profile.battery.capacity_kwh,
            self.loop.limits.max_battery_state_age_s,
            home=self.loop.profile.home is not None,
        )

    def close(self) -> None:
        """Close the databases."""
        self.store.close()
        self.ledger.close()
        if self.day_ahead_store is not None:
            self.day_ahead_store.close()


def served_profile(settings: ControllerSettings) -> Profile:
    """The profile the daemon serves, whose cadence is the daemon's; a `schedule.cadence` that
    says otherwise is refused with what to do instead (an owner who wrote "hour" and was handed
    a 5-minute bundle should hear so, not get a daemon that ticks twelve times as often)."""
    profile = get_profile(settings.policy.resolved_profile())
    try:
        require_live(profile, "the daemon")
    except ValueError as error:
        raise ModelBundleError(f"{settings.policy.model_dir}: {error}") from None
    if settings.schedule.cadence not in (None, profile.cadence.name):
        step_s = profile.cadence.step_s
        every = "hour" if step_s == HOUR_S else f"{step_s // 60}-minute slot"
        raise ModelBundleError(
            f"{settings.policy.model_dir}: profile {profile.name} was trained to decide "
            f"every {every}, but schedule.cadence is {settings.schedule.cadence!r}; set "
            f'[schedule] cadence = "{profile.cadence}" or serve a bundle of that cadence'
        )
    rule = settings.battery.home_rule(profile.home)
    if rule != (profile.home or ARBITRAGE_RULE):
        trained = profile.home or ARBITRAGE_RULE
        behind = "with nothing behind the meter" if profile.home is None else "behind the meter"
        raise ModelBundleError(
            f"{settings.policy.model_dir}: profile {profile.name} was trained {behind} for "
            f"export {trained.export}, grid charging {'on' if trained.grid_charging else 'off'}; "
            f"[battery] asks for export {rule.export}, grid charging "
            f"{'on' if rule.grid_charging else 'off'}: serve a bundle trained for that "
            "(models/da5-home: export none, grid charging on) or change [battery]"
        )
    return profile


def build(
    settings: ControllerSettings,
    *,
    with_bus: bool = True,
    ledger_path: Path | None = None,
    decide_by_s: float | None = None,
    clock: Callable[[], float] = time.time,
    one_off: bool = False,
    on_sim_clock: Callable[[SimClock], None] | None = None,
) -> Parts:
    """Load the model (refusing a bad bundle) and build the loop and its adapters."""
    trained = served_profile(settings)
    loaded = load_policy(settings.policy.checked_model_dir(), trained)
    profile = with_reserve(trained, settings.battery.reserve_percent)  # what the loop runs
    metrics = controller_metrics(clock, day_ahead=profile.observation.needs_day_ahead)
    metrics.model_loaded(
        loaded.model_id, profile.name, loaded.observation_version, loaded.plan_hint
    )
    # the ledger first: a corrupt one refuses the start before any cache is opened
    ledger, owner = _ledger_and_owner(settings, profile, ledger_path, one_off=one_off)
    metrics.owner_mode_set(owner.mode, changed=False)
    store = price_store(settings)
    hooks = _link_hooks(settings, profile, metrics, clock, on_sim_clock, one_off=one_off)
    if with_bus:  # the install's unguessable client id (stores/client_id.py)
        base = f"rtp-battery-controller-{settings.site_id}"
        hooks.client_id = install_client_id(base, settings.state_dir)
    session, link = mqtt_session(settings, hooks) if with_bus else (None, None)
    metrics.mqtt_state(False)
    g = settings.guardrails
    prices = PRICE_SOURCES[settings.price_source](settings, DroppedPrints(metrics).report)
    day_ahead = None
    if profile.observation.needs_day_ahead:
        day_ahead_store = DayAheadStore(settings.state_dir / "day_ahead.sqlite3")
        day_ahead = DayAheadFeed(prices, day_ahead_store)
    loop = ControlLoop(
        site_id=settings.site_id,
        profile=profile,
        policy=loaded.policy,
        prices=prices,
        store=store,
        ledger=ledger,
        sink=link,
        battery_state=link or NoBatteryState(),
        metrics=metrics,
        limits=GuardrailLimits(
            g.max_price_age_s, g.max_battery_state_age_s, g.max_battery_state_future_s
        ),
        decide_by_s=settings.schedule.decide_by_s(profile.cadence)
        if decide_by_s is None
        else decide_by_s,
        day_ahead=day_ahead,
        owner=owner,
        timing=settings.slot_timing(),
        home=HomeEnergyStore(settings.state_dir / HOME_ENERGY_FILE) if profile.home else None,
    )
    ahead_store = day_ahead.store if day_ahead else None
    return Parts(loop, metrics, session, link, store, ledger, prices, ahead_store)


def _ledger_and_owner(
    settings: ControllerSettings, profile: Profile, ledger_path: Path | None, *, one_off: bool
) -> tuple[Ledger, OwnerOverride]:
    """The ledger (durable on the system clock) and the owner's mode that records into it."""
    path = ledger_path or settings.state_dir / "ledger.sqlite3"
    if not one_off:  # decide-once's dry run works on a scratch copy: nothing was lost there
        _warn_if_ledger_lost(path, settings.state_dir)
    ledger = Ledger(path, durable=settings.clock == "system")
    step_s = profile.cadence.step_s
    owner = OwnerOverride(settings.site_id, ledger, OwnerModeFile(settings.state_dir), step_s)
    return ledger, owner


def _link_hooks(
    settings: ControllerSettings,
    profile: Profile,
    metrics: ControllerMetrics,
    clock: Callable[[], float],
    on_sim_clock: Callable[[SimClock], None] | None,
    *,
    one_off: bool,
) -> LinkHooks:
    """What the battery link tells the daemon (metrics, the state check, the replay's clock);
    a one-off run (`decide-once`) announces nothing and has a client id of its own."""
    return LinkHooks(
        on_state_rejected=metrics.battery_state_rejected,
        on_message_dropped=metrics.message_dropped,
        on_connection=metrics.mqtt_state,
        on_state=lambda state: metrics.battery_charge(
            state.charge_kwh, state.as_of_utc.timestamp()
        ),
        state_check=state_check(profile, settings, None if on_sim_clock is not None else clock),
        on_sim_clock=on_sim_clock,
        announce=not one_off,
        client_suffix="-once" if one_off else "",
        discovery=settings.homeassistant.discovery and not one_off,
    )


USED_BEFORE = ("prices.sqlite3", "owner_mode.json", "mqtt_client_suffix")
"""Files a daemon leaves in its state dir: with any of them there, a missing ledger was lost."""


def _warn_if_ledger_lost(ledger_path: Path, state_dir: Path) -> None:
    """A fresh ledger in a state dir that was used before says so: the decisions, rewards and
    P&L it held are gone, and "first decision wins" restarts from nothing (a deleted ledger
    used to start afresh without a word)."""
    if ledger_path.exists():
        return
    traces = [name for name in USED_BEFORE if (state_dir / name).exists()]
    if traces:
        log.warning(
            "no ledger at %s although this state dir was used before (%s): starting a fresh "
            "ledger; the earlier decisions, rewards and P&L are not in it (restore the file "
            "from a backup, with the daemon stopped, to keep them)",
            ledger_path,
            ", ".join(traces),
        )
