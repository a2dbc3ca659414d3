"""Wiring: build the concrete adapters from settings and run the controller.

The only place that knows about every adapter. `run` blocks until `stop` is set (SIGTERM),
then lets the tick in progress finish, publishes `offline`, and returns.
"""

from __future__ import annotations

import logging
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
from controller.control_loop import ControlLoop
from controller.core.guardrails import GuardrailLimits
from controller.core.profiles import get_profile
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

    def close(self) -> None:
        """Close the databases."""
        self.store.close()
        self.ledger.close()


def comed_client(settings: ControllerSettings) -> ComedClient:
    """The ComEd client from settings."""
    c = settings.comed
    return ComedClient(
        base_url=c.base_url,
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
) -> Parts:
    """Load the model (refusing a bad bundle) and build the loop and its adapters."""
    profile = get_profile(settings.policy.profile)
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
        )
    metrics.mqtt_state(False)
    g = settings.guardrails
    loop = ControlLoop(
        site_id=settings.site_id,
        profile=profile,
        policy=policy,
        prices=comed_client(settings),
        store=store,
        ledger=ledger,
        sink=bus,
        battery_state=bus or NoBatteryState(),
        metrics=metrics,
        limits=GuardrailLimits(g.max_price_age_s, g.max_battery_state_age_s),
        decide_by_s=settings.schedule.decide_by_minute * 60 if decide_by_s is None else decide_by_s,
    )
    return Parts(loop, metrics, bus, store, ledger)


def run(settings: ControllerSettings, stop: threading.Event) -> int:
    """Run until `stop` is set; returns the exit code."""
    parts = build(settings)
    assert parts.bus is not None
    bus = parts.bus
    notifier = SystemdNotifier()
    if settings.metrics.enabled:
        _, port = parts.metrics.serve(settings.metrics.host, settings.metrics.port)
        log.info("metrics on http://%s:%d/metrics", settings.metrics.host, port)
    bus.start()

    def job() -> None:
        now = datetime.now(UTC)
        if parts.loop.needs_tick(now):
            parts.loop.tick(now)

    scheduler = build_scheduler(
        job,
        settings.schedule,
        parts.metrics.scheduler_errors.inc,
        parts.metrics.scheduler_misfires.inc,
    )
    scheduler.start()
    notifier.ready(f"model {parts.loop.policy.model_id}")
    log.info("controller running: site %s, model %s", settings.site_id, parts.loop.policy.model_id)
    interval = watchdog_interval_s() or 10.0
    while not stop.wait(interval):
        if scheduler.running and bus.loop_alive():
            notifier.watchdog()
        else:
            log.error("scheduler or MQTT loop is not alive; withholding the watchdog ping")
    log.info("stopping: finishing the tick in progress")
    notifier.stopping()
    scheduler.shutdown(wait=True)
    bus.stop()
    parts.close()
    log.info("stopped")
    return 0
