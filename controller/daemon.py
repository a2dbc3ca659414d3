"""Wiring: build the concrete adapters from settings and run the controller.

The only place that knows about every adapter. `run` blocks until `stop` is set (SIGTERM),
then lets the tick in progress finish, publishes `offline`, and returns.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from controller.adapters.comed_client import ComedClient
from controller.adapters.mqtt_client import ControllerBus, Topics
from controller.adapters.prometheus_metrics import ControllerMetrics
from controller.adapters.sb3_policy import Sb3DqnPolicy
from controller.adapters.systemd_notify import SystemdNotifier, watchdog_interval_s
from controller.control_loop import ControlLoop, DayAheadFeed
from controller.core.guardrails import GuardrailLimits
from controller.core.profiles import get_profile
from controller.day_ahead_store import DayAheadStore
from controller.ledger import Ledger
from controller.messages import BatteryState
from controller.price_store import PriceStore
from controller.scheduler import build_scheduler
from controller.settings import ControllerSettings

log = logging.getLogger(__name__)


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
    bus: ControllerBus | None
    store: PriceStore
    ledger: Ledger
    day_ahead_store: DayAheadStore | None = None

    def close(self) -> None:
        """Close the databases."""
        self.store.close()
        self.ledger.close()
        if self.day_ahead_store is not None:
            self.day_ahead_store.close()


def comed_client(settings: ControllerSettings) -> ComedClient:
    """The ComEd client from settings."""
    c = settings.comed
    return ComedClient(
        base_url=c.base_url,
        day_ahead_url=c.resolved_day_ahead_url(),
        connect_timeout_s=c.connect_timeout_s,
        read_timeout_s=c.read_timeout_s,
        max_attempts=c.max_attempts,
        backoff_s=c.backoff_s,
    )


def build(
    settings: ControllerSettings,
    *,
    with_bus: bool = True,
    ledger_path: Path | None = None,
    decide_by_s: float | None = None,
    clock: Callable[[], float] = time.time,
    one_off: bool = False,
    on_sim_clock: Callable[[datetime], None] | None = None,
) -> Parts:
    """Load the model (refusing a bad bundle) and build the loop and its adapters."""
    profile = get_profile(settings.policy.resolved_profile())
    policy = Sb3DqnPolicy.load(settings.policy.model_dir, profile)
    metrics = ControllerMetrics(clock)
    assert policy.manifest is not None
    metrics.model_loaded(policy.model_id, profile.name, policy.manifest.observation.version)
    store = PriceStore(
        settings.state_dir / "prices.sqlite3",
        settings.comed.interval_stamp,
        settings.comed.min_prints_per_hour,
    )
    ledger = Ledger(ledger_path or settings.state_dir / "ledger.sqlite3")
    bus = None
    if with_bus:
        client_id = settings.mqtt.client_id or f"rtp-battery-controller-{settings.site_id}"
        bus = ControllerBus(
            settings.mqtt,
            Topics(settings.topic_prefix),
            f"{client_id}-once" if one_off else client_id,
            on_state_rejected=metrics.battery_state_rejected,
            on_connection=metrics.mqtt_state,
            announce=not one_off,
            on_sim_clock=on_sim_clock,
        )
    metrics.mqtt_state(False)
    g = settings.guardrails
    comed = comed_client(settings)  # one client (one keep-alive session) for both feeds
    day_ahead = None
    if profile.observation.needs_day_ahead:
        day_ahead_store = DayAheadStore(settings.state_dir / "day_ahead.sqlite3")
        day_ahead = DayAheadFeed(comed, day_ahead_store)
    loop = ControlLoop(
        site_id=settings.site_id,
        profile=profile,
        policy=policy,
        prices=comed,
        store=store,
        ledger=ledger,
        sink=bus,
        battery_state=bus or NoBatteryState(),
        metrics=metrics,
        limits=GuardrailLimits(g.max_price_age_s, g.max_battery_state_age_s),
        decide_by_s=settings.schedule.decide_by_minute * 60 if decide_by_s is None else decide_by_s,
        day_ahead=day_ahead,
    )
    return Parts(loop, metrics, bus, store, ledger, day_ahead.store if day_ahead else None)


class SimClockTicker:
    """Ticks on `…/sim/clock` messages (lockstep replay) instead of the wall-clock cron.

    paho's thread only enqueues; a worker thread runs the tick, so the MQTT loop never blocks.
    """

    def __init__(self) -> None:
        self._job: Callable[[datetime], None] = lambda now: None
        self._on_error: Callable[[], None] = lambda: None
        self._queue: queue.Queue[datetime | None] = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="sim-clock", daemon=True)
        self.latest_utc = 0.0

    def offer(self, now: datetime) -> None:
        """Called from paho's thread for each clock message."""
        self.latest_utc = max(self.latest_utc, now.timestamp())
        self._queue.put(now)

    def _work(self) -> None:
        while (now := self._queue.get()) is not None:
            try:
                self._job(now)
            except Exception:  # a failed tick is counted and logged, the loop goes on
                self._on_error()
                log.exception("tick for simulated time %s failed", now)

    def bind(self, job: Callable[[datetime], None], on_error: Callable[[], None]) -> None:
        """Set the tick and the error counter (the loop is built after the clock exists)."""
        self._job, self._on_error = job, on_error

    def start(self) -> None:
        """Start the worker."""
        self._thread.start()

    def alive(self) -> bool:
        """Whether the worker runs."""
        return self._thread.is_alive()

    def shutdown(self) -> None:
        """Finish the tick in progress, then stop."""
        self._queue.put(None)
        self._thread.join()


class SystemTicker:
    """The UTC cron scheduler (see scheduler.py)."""

    def __init__(
        self,
        job: Callable[[datetime], None],
        settings: ControllerSettings,
        metrics: ControllerMetrics,
    ) -> None:
        self.scheduler = build_scheduler(
            lambda: job(datetime.now(UTC)),
            settings.schedule,
            metrics.scheduler_errors.inc,
            metrics.scheduler_misfires.inc,
        )

    def start(self) -> None:
        """Start the scheduler (one run immediately: start-up catch-up)."""
        self.scheduler.start()

    def alive(self) -> bool:
        """Whether the scheduler runs."""
        return bool(self.scheduler.running)

    def shutdown(self) -> None:
        """Wait for the running tick, then stop."""
        self.scheduler.shutdown(wait=True)


def run(settings: ControllerSettings, stop: threading.Event) -> int:
    """Run until `stop` is set; returns the exit code."""
    simulated = settings.clock == "mqtt"
    sim = SimClockTicker() if simulated else None
    parts = build(
        settings,
        clock=(lambda: sim.latest_utc) if sim else time.time,
        on_sim_clock=sim.offer if sim else None,
    )
    assert parts.bus is not None
    bus = parts.bus
    loop = parts.loop

    def job(now: datetime) -> None:
        if simulated or loop.needs_tick(now):  # a replayed hour is re-ticked after a restart
            loop.tick(now)

    ticker: SimClockTicker | SystemTicker
    if sim is not None:
        sim.bind(job, parts.metrics.scheduler_errors.inc)
        ticker = sim
    else:
        ticker = SystemTicker(job, settings, parts.metrics)
    notifier = SystemdNotifier()
    if settings.metrics.enabled:
        _, port = parts.metrics.serve(settings.metrics.host, settings.metrics.port)
        log.info("metrics on http://%s:%d/metrics", settings.metrics.host, port)
    ticker.start()
    bus.start()
    notifier.ready(f"model {loop.policy.model_id}")
    log.info(
        "controller running: site %s, model %s, clock %s",
        settings.site_id,
        loop.policy.model_id,
        settings.clock,
    )
    interval = watchdog_interval_s() or 10.0
    while not stop.wait(interval):
        if ticker.alive() and bus.loop_alive():
            notifier.watchdog()
        else:
            log.error("scheduler or MQTT loop is not alive; withholding the watchdog ping")
    log.info("stopping: finishing the tick in progress")
    notifier.stopping()
    ticker.shutdown()
    bus.stop()
    parts.close()
    log.info("stopped")
    return 0
