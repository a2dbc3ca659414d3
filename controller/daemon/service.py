"""Running the daemon: `run`, on the parts built by parts.py:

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
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime

from controller.adapters.systemd.notify import SystemdNotifier, watchdog_interval_s
from controller.app.owner_view import OwnerView
from controller.app.ports import BatteryLink
from controller.app.replay_clock import sim_ack
from controller.app.scheduler import SimClockTicker, SystemTicker
from controller.core.profiles import get_profile
from controller.daemon.parts import Parts, build
from controller.errors import RtpBatteryError, TickAborted
from controller.registry import load_policy, print_rules
from controller.settings import ControllerSettings
from controller.stores.instance_lock import acquire_instance_lock

__all__ = ["EXIT_PART_DIED", "reload_policy", "run"]

log = logging.getLogger(__name__)

EXIT_PART_DIED = 3
"""The exit code when the scheduler or paho's thread died: not 0, so `Restart=on-failure`
restarts the daemon (2 is a typed start-up error, which a restart would not mend)."""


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
    parts.metrics.model_loaded(
        loaded.model_id, parts.loop.profile.name, loaded.observation_version, loaded.plan_hint
    )
    parts.metrics.model_reloaded(True)
    log.info("reloaded model bundle %s: %s (was %s)", resolved, loaded.model_id, old)
    return True


def _await_bus(link: BatteryLink, settings: ControllerSettings, stop: threading.Event) -> None:
    """Before the first tick: the broker connection and the retained battery state (bounded)."""
    wait_s = settings.schedule.startup_wait_s
    if link.wait_ready(wait_s, stop):
        log.info("MQTT connected and battery state received; first tick")
    elif not stop.is_set():
        what = "battery state" if link.connected() else "MQTT connection"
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
    budget_s = None if simulated else print_rules(settings).tick_deadline_s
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
