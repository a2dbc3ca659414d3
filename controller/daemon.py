"""Wiring: build the concrete adapters from settings and run the controller.

The only place that knows about every adapter. `run`:

1. connects to the broker and waits (bounded, `schedule.startup_wait_s`) for the connection and
   the retained battery state *before* the first tick — a tick without them would idle the
   hour as `stale_battery_state`, and the first decision wins the hour;
2. starts the ticker (UTC cron with a start-up run, or the replay's simulated clock), tells
   systemd READY, and pings the watchdog while the ticker and the MQTT loop live;
3. on SIGHUP (`reload` event) re-resolves `policy.model_dir` (a retrain may have switched a
   symlink), verifies and loads the new bundle and swaps it in; a bundle that fails keeps the
   old one;
4. on SIGTERM (`stop`) aborts the ComEd request in flight, lets the tick finish, publishes
   `offline`, and returns 0.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from controller.adapters.mqtt.battery_link import MqttBatteryLink
from controller.adapters.mqtt.session import MqttSession
from controller.adapters.systemd.notify import SystemdNotifier, watchdog_interval_s
from controller.app.control_loop import ControlLoop, DayAheadFeed, TickResult
from controller.app.owner_override import OwnerOverride
from controller.app.owner_view import OwnerView
from controller.app.ports import MarketPrices
from controller.app.replay_clock import sim_ack
from controller.app.scheduler import SimClockTicker, SystemTicker
from controller.app.status import controller_status, publish_status
from controller.core.cadence import Cadence
from controller.core.guardrails import GuardrailLimits, battery_state_problem
from controller.core.prints import PricePoint
from controller.core.profiles import Profile, get_profile, with_reserve
from controller.core.timestamps import HOUR_S, format_iso_utc
from controller.errors import ModelBundleError, RtpBatteryError, TickAborted
from controller.registry import (
    PRICE_SOURCES,
    LinkHooks,
    controller_metrics,
    load_policy,
    mqtt_session,
)
from controller.settings import ControllerSettings
from controller.stores.client_id import install_client_id
from controller.stores.day_ahead import DayAheadStore
from controller.stores.instance_lock import acquire_instance_lock
from controller.stores.ledger import Ledger
from controller.stores.owner_mode import OwnerModeFile
from controller.stores.prices import PriceStore
from controller.wire.messages import BatteryState, SimClock

if TYPE_CHECKING:  # built by the registry; named here for the annotations
    from controller.adapters.prometheus.metrics import ControllerMetrics

log = logging.getLogger(__name__)
EXIT_PART_DIED = 3
"""The exit code when the scheduler or paho's thread died: not 0, so `Restart=on-failure`
restarts the daemon (2 is a typed start-up error, which a restart would not mend)."""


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
    link: MqttBatteryLink | None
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
        publish_status(self.session, controller_status(self.loop, decision, state, now.timestamp()))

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
    if settings.schedule.cadence not in (None, profile.cadence.name):
        step_s = profile.cadence.step_s
        every = "hour" if step_s == HOUR_S else f"{step_s // 60}-minute slot"
        raise ModelBundleError(
            f"{settings.policy.model_dir}: profile {profile.name} was trained to decide "
            f"every {every}, but schedule.cadence is {settings.schedule.cadence!r}; set "
            f'[schedule] cadence = "{profile.cadence}" or serve a bundle of that cadence'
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
    metrics.model_loaded(loaded.model_id, profile.name, loaded.observation_version)
    # the ledger first: a corrupt one refuses the start before any cache is opened
    ledger, owner = _ledger_and_owner(settings, profile, ledger_path, one_off=one_off)
    metrics.owner_mode_set(owner.mode, changed=False)
    store = PriceStore(
        settings.state_dir / "prices.sqlite3",
        settings.comed.interval_stamp,
        settings.comed.min_prints_per_hour,
    )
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
        decide_by_s=_decide_by_s(settings, profile.cadence) if decide_by_s is None else decide_by_s,
        day_ahead=day_ahead,
        owner=owner,
        timing=settings.slot_timing(),
    )
    ahead_store = day_ahead.store if day_ahead else None
    return Parts(loop, metrics, session, link, store, ledger, prices, ahead_store)


def _decide_by_s(settings: ControllerSettings, cadence: Cadence) -> float:
    """How long into a step a missing input keeps it pending: `schedule.decide_by_minute`
    for an hour, `schedule.slot_decide_by_s` for a step inside it."""
    schedule = settings.schedule
    if cadence.decides_inside_the_hour:
        return schedule.slot_decide_by_s
    return schedule.decide_by_minute * 60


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


def reload_policy(parts: Parts, settings: ControllerSettings) -> bool:
    """SIGHUP: load `policy.model_dir` afresh and swap it in; on any failure keep the old one."""
    bundle = settings.policy.model_dir
    try:
        resolved = bundle.resolve(strict=True)  # a retrain may have switched a symlink
        # checked against the trained profile (the loop's may carry the owner's reserve)
        loaded = load_policy(resolved, get_profile(parts.loop.profile.name))
    except (RtpBatteryError, OSError) as error:
        parts.metrics.model_reloaded(False)
        log.error("reload refused, keeping model %s: %s", parts.loop.policy.model_id, error)
        return False
    old = parts.loop.replace_policy(loaded.policy)
    parts.metrics.model_loaded(loaded.model_id, parts.loop.profile.name, loaded.observation_version)
    parts.metrics.model_reloaded(True)
    log.info("reloaded model bundle %s: %s (was %s)", resolved, loaded.model_id, old)
    return True


def _await_bus(link: MqttBatteryLink, settings: ControllerSettings, stop: threading.Event) -> None:
    """Before the first tick: the broker connection and the retained battery state (bounded)."""
    wait_s = settings.schedule.startup_wait_s
    if link.wait_ready(wait_s, stop):
        log.info("MQTT connected and battery state received; first tick")
    elif not stop.is_set():
        what = "battery state" if link.session.connected.is_set() else "MQTT connection"
        log.warning(
            "no %s after %.0f s; ticking anyway (a guardrail idle before the decide-by minute "
            "stays pending, so the hour is retried)",
            what,
            wait_s,
        )


def run(
    settings: ControllerSettings, stop: threading.Event, reload: threading.Event | None = None
) -> int:
    """Run until `stop` is set; `reload` (SIGHUP) reloads the model; returns the exit code.

    One daemon per state dir: a second one fails at once, naming the holder's pid.
    """
    with acquire_instance_lock(settings.state_dir):
        return _run_locked(settings, stop, reload)


def _job(
    parts: Parts, settings: ControllerSettings, sim: SimClockTicker | None, owner_view: OwnerView
) -> Callable[[datetime], bool]:
    """The tick the ticker runs: the policy's step, the owner's command, the owner's view."""
    simulated = sim is not None
    budget_s = None if simulated else settings.comed.tick_deadline_s
    tick_lock = threading.Lock()  # the cron's tick and an owner's extra tick never overlap
    loop = parts.loop

    def job(now: datetime) -> bool:
        """One tick; True when it published a command (the replay needs no `sim/ack` then)."""
        with tick_lock:
            if sim is None:  # a tick that waited for the lock decides for when it runs
                now = datetime.now(UTC)
            else:
                loop.day_ahead_until_utc = sim.day_ahead_until_utc
            published = False
            try:
                if simulated or parts.loop.needs_tick(now):  # a replayed hour is re-ticked
                    published = parts.tick(now, budget_s).published
            except TickAborted as error:  # stopping: the tick decides nothing
                log.info("tick for %s abandoned: %s", now.isoformat(), error)
                return False
            published = loop.publish_owner(now.timestamp()) or published
            owner_view.refresh(now.timestamp())
            if settings.homeassistant.discovery:  # what the discovery entities read
                try:
                    parts.publish_status(now)
                except Exception:  # the owner's view must never break the decision loop
                    log.exception("publishing the controller status failed")
            return published

    return job


def _run_locked(
    settings: ControllerSettings, stop: threading.Event, reload: threading.Event | None
) -> int:
    simulated = settings.clock == "mqtt"
    sim = SimClockTicker() if simulated else None
    parts = build(
        settings,
        clock=(lambda: sim.latest_utc) if sim else time.time,
        on_sim_clock=sim.offer if sim else None,
    )
    assert parts.session is not None and parts.link is not None
    session, loop = parts.session, parts.loop
    if sim is None:
        loop.wall_clock = time.time  # decisions are stamped when taken (control_loop.py)
    assert loop.owner is not None
    owner_view = OwnerView(loop.owner, parts.metrics, session)
    job = _job(parts, settings, sim, owner_view)
    ticker: SimClockTicker | SystemTicker
    if sim is not None:
        sim.bind(job, parts.metrics.scheduler_errors.inc, sim_ack(session))
        ticker = sim
    else:
        ticker = SystemTicker(job, settings.schedule, parts.metrics, loop.profile.cadence)
    owner_view.bind(ticker, (lambda: sim.latest_utc) if sim else time.time)
    notifier = SystemdNotifier()
    _serve_metrics(parts, settings)
    session.start()
    _await_bus(parts.link, settings, stop)
    if stop.is_set():  # a stop during start-up decides nothing: no tick from aborted fetches
        log.info("stopped during start-up, before the first tick")
        session.stop()
        parts.close()
        return 0
    ticker.start()
    notifier.ready(f"model {loop.policy.model_id}")
    log.info(
        "controller running: site %s, model %s, clock %s",
        settings.site_id,
        loop.policy.model_id,
        settings.clock,
    )
    healthy = _serve(parts, settings, ticker, notifier, stop, reload or threading.Event())
    return _shut_down(parts, ticker, notifier, healthy=healthy)


def _serve_metrics(parts: Parts, settings: ControllerSettings) -> None:
    """/metrics before anything else starts: a taken port stops the start (exit 2) with the
    databases closed."""
    if not settings.metrics.enabled:
        return
    try:
        _, port = parts.metrics.serve(settings.metrics.host, settings.metrics.port)
    except RtpBatteryError:
        parts.close()  # nothing started yet: close the databases, say why (exit 2)
        raise
    log.info("metrics on http://%s:%d/metrics", settings.metrics.host, port)


def _shut_down(
    parts: Parts,
    ticker: SimClockTicker | SystemTicker,
    notifier: SystemdNotifier,
    *,
    healthy: bool,
) -> int:
    """Abort the fetches, finish the tick, say `offline`, close the stores; the exit code
    (`EXIT_PART_DIED` when a part died, so that systemd restarts the daemon)."""
    log.info("stopping: aborting ComEd requests, finishing the tick in progress")
    notifier.stopping()
    parts.prices.abort()
    ticker.shutdown()
    assert parts.session is not None
    parts.session.stop()  # `offline`, also when paho's thread is the part that died
    parts.close()
    if not healthy:
        log.error(
            "stopped because a part died; exit %d so that systemd restarts the daemon",
            EXIT_PART_DIED,
        )
        return EXIT_PART_DIED
    log.info("stopped")
    return 0


def _serve(
    parts: Parts,
    settings: ControllerSettings,
    ticker: SimClockTicker | SystemTicker,
    notifier: SystemdNotifier,
    stop: threading.Event,
    reload: threading.Event,
) -> bool:
    """Watchdog pings and SIGHUP reloads until `stop`; False when the scheduler or paho's
    network thread died (the caller stops the daemon with `EXIT_PART_DIED` then: a daemon
    that cannot tick, or cannot hear, must not go on looking `online`)."""
    interval_s = watchdog_interval_s() or 10.0
    next_ping = time.monotonic()
    while not stop.is_set():
        if reload.is_set():
            reload.clear()
            notifier.reloading()
            reload_policy(parts, settings)
            notifier.ready(f"model {parts.loop.policy.model_id}")
        if time.monotonic() >= next_ping:
            next_ping = time.monotonic() + interval_s
            assert parts.session is not None
            if not (ticker.alive() and parts.session.loop_alive()):
                dead = "the scheduler" if not ticker.alive() else "the MQTT network thread"
                log.error("%s is not alive; stopping (no watchdog ping)", dead)
                return False
            notifier.watchdog()
        stop.wait(min(0.2, interval_s))
    return True
