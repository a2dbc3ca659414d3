"""When ticks happen: the UTC cron (APScheduler 3.11), or the replay's simulated clock.

`SystemTicker`: hourly scheduling in UTC (immune to DST by construction).

A cron job fires at minutes `first_attempt, first_attempt + retry, …, decide_by` past every UTC
hour. Each firing calls `tick` unless the hour is already decided and published; the tick
itself decides with the guardrail once `decide_by` has passed. `misfire_grace_time` lets a late
firing (suspend, pause) still run; `coalesce` turns a backlog into one run; `max_instances=1`
prevents overlapping ticks. Errors and misfires are logged and counted.

`SimClockTicker`: one tick per `…/sim/clock` message (lockstep replay; see docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from apscheduler.events import EVENT_JOB_ERROR, EVENT_JOB_MISSED, JobExecutionEvent
from apscheduler.schedulers.background import BackgroundScheduler
from apscheduler.triggers.cron import CronTrigger

from controller.app.settings import ScheduleSettings
from controller.core.cadence import HOURLY, Cadence
from controller.wire.messages import SimClock

if TYPE_CHECKING:
    from controller.adapters.prometheus.metrics import ControllerMetrics

__all__ = [
    "SimClockTicker",
    "SystemTicker",
    "attempt_minutes",
    "build_scheduler",
    "event_listener",
    "hourly_trigger",
]

log = logging.getLogger(__name__)
JOB_ID = "hourly-decision"
EXTRA_TICK_JOIN_S = 60.0
"""How long a stop waits for an owner's extra tick in progress (its fetches share the tick
deadline, so it ends well before; systemd's TimeoutStopSec is 90 s)."""
OWNER_JOB_ID = "owner-mode"


def attempt_minutes(schedule: ScheduleSettings) -> list[int]:
    """Minutes past the hour at which the job fires; the last one is `decide_by`."""
    minutes = list(
        range(
            schedule.first_attempt_minute,
            schedule.decide_by_minute + 1,
            schedule.retry_every_minutes,
        )
    )
    if minutes[-1] != schedule.decide_by_minute:
        minutes.append(schedule.decide_by_minute)
    return minutes


def hourly_trigger(schedule: ScheduleSettings, cadence: Cadence = HOURLY) -> CronTrigger:
    """UTC cron trigger for the attempts (hourly cadence), or every minute at the decision
    delay's second (a step inside the hour: each step's first attempt, then a retry a minute
    later…; a decided step's minutes only republish).

    `cadence` is the served profile's (`schedule.cadence` only asserts it, see
    `daemon.served_profile`)."""
    if cadence.decides_inside_the_hour:
        return CronTrigger(minute="*", second=schedule.decision_delay_s, timezone=UTC)
    return CronTrigger(minute=",".join(map(str, attempt_minutes(schedule))), second=0, timezone=UTC)


def event_listener(
    on_error: Callable[[], None], on_misfire: Callable[[], None]
) -> Callable[[JobExecutionEvent], None]:
    """Turn scheduler events into metrics and log lines."""

    def listener(event: JobExecutionEvent) -> None:
        if event.code == EVENT_JOB_MISSED:
            on_misfire()
            log.warning("scheduled tick for %s missed (too late to run)", event.scheduled_run_time)
        elif event.code == EVENT_JOB_ERROR:
            on_error()
            log.error("scheduled tick failed", exc_info=event.exception)

    return listener


def build_scheduler(
    job: Callable[[], object],
    schedule: ScheduleSettings,
    on_error: Callable[[], None],
    on_misfire: Callable[[], None],
    run_now: bool = True,
    cadence: Cadence = HOURLY,
) -> BackgroundScheduler:
    """A started-later BackgroundScheduler with the hourly job (and one run at start-up)."""
    scheduler = BackgroundScheduler(timezone=UTC)
    scheduler.add_listener(event_listener(on_error, on_misfire), EVENT_JOB_ERROR | EVENT_JOB_MISSED)
    scheduler.add_job(
        job,
        hourly_trigger(schedule, cadence),
        id=JOB_ID,
        misfire_grace_time=schedule.misfire_grace_s,
        coalesce=True,
        max_instances=1,
        next_run_time=datetime.now(UTC) if run_now else None,
    )
    return scheduler


class SimClockTicker:
    """Ticks on `…/sim/clock` messages (lockstep replay) instead of the wall-clock cron.

    paho's thread only enqueues; a worker thread runs the tick, so the MQTT loop never blocks.
    """

    def __init__(self) -> None:
        self._job: Callable[[datetime], bool] = lambda now: False
        self._on_error: Callable[[], None] = lambda: None
        self._on_done: Callable[[datetime], None] = lambda now: None
        self._queue: queue.Queue[tuple[datetime, bool] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="sim-clock", daemon=True)
        self.latest_utc = 0.0
        self.day_ahead_until_utc: float | None = None

    def offer(self, clock: SimClock) -> None:
        """Called from paho's thread for each clock message."""
        now = clock.now_utc
        if clock.day_ahead_until_utc is not None:
            self.day_ahead_until_utc = clock.day_ahead_until_utc.timestamp()
        self.latest_utc = max(self.latest_utc, now.timestamp())
        self._queue.put((now, True))

    def run_soon(self) -> None:
        """One more tick at the latest simulated time (an owner's mode change), which
        acknowledges nothing: the replay's clock did not ask for it. Before the first clock
        message there is no simulated time to tick at; that message's tick comes anyway."""
        if self.latest_utc > 0:
            self._queue.put((datetime.fromtimestamp(self.latest_utc, UTC), False))

    def run_at(self, when_utc: float) -> None:
        """Nothing to schedule: every clock message ticks, the first past `when_utc` too."""

    def _work(self) -> None:
        while (item := self._queue.get()) is not None:
            now, acknowledge = item
            published = False
            try:
                published = self._job(now)
            except Exception:  # a failed tick is counted and logged, the loop goes on
                self._on_error()
                log.exception("tick for simulated time %s failed", now)
            if not published and acknowledge:  # a command tells the replay the tick is over
                self._on_done(now)

    def bind(
        self,
        job: Callable[[datetime], bool],
        on_error: Callable[[], None],
        on_done: Callable[[datetime], None] = lambda now: None,
    ) -> None:
        """Set the tick (True: it published a command), the error counter and the "tick over
        without a command" acknowledgement (the loop is built after the clock exists)."""
        self._job, self._on_error, self._on_done = job, on_error, on_done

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
    """The UTC cron scheduler (see scheduler.py), plus the owner's extra ticks.

    Extra ticks (a mode change, an expiry) go through one worker and a "run again" flag, not
    one scheduler job each: the flag is cleared *before* the tick runs, so a change that
    arrives during a tick always gets a tick after it, and a burst of 200 changes in a second
    costs a few ticks, the last of which sees the last change. (Date jobs keyed by the second
    were skipped while an earlier one still ran, leaving the battery on a stale mode.)
    """

    def __init__(
        self,
        job: Callable[[datetime], object],
        schedule: ScheduleSettings,
        metrics: ControllerMetrics,
        cadence: Cadence,
    ) -> None:
        self._job: Callable[[], object] = lambda: job(datetime.now(UTC))
        self._misfire_grace_s = schedule.misfire_grace_s
        self._on_error = metrics.scheduler_errors.inc
        self._again = threading.Event()
        self._stopping = False
        self._extra = threading.Thread(target=self._run_extra, name="owner-ticks", daemon=True)
        self.scheduler = build_scheduler(
            self._job,
            schedule,
            metrics.scheduler_errors.inc,
            metrics.scheduler_misfires.inc,
            cadence=cadence,
        )

    def run_soon(self) -> None:
        """One extra tick now (an owner's mode change takes effect at once); calls during a
        tick ask for one more after it, calls before it starts share it."""
        self._again.set()

    def run_at(self, when_utc: float) -> None:
        """An extra tick at `when_utc` (a forced mode's expiry): a date job that asks for one;
        a later call for the same moment replaces it."""
        self.scheduler.add_job(
            self.run_soon,
            "date",
            run_date=datetime.fromtimestamp(when_utc, UTC),
            id=f"{OWNER_JOB_ID}-{when_utc:.3f}",
            replace_existing=True,
            misfire_grace_time=self._misfire_grace_s,
        )

    def _run_extra(self) -> None:
        """The extra ticks' worker: wait for the flag, clear it, tick; until shutdown."""
        while True:
            self._again.wait()
            self._again.clear()  # before the check: a stop's wake-up is never cleared away
            if self._stopping:
                return
            try:
                self._job()
            except Exception:  # counted and logged like a failed cron tick; the worker goes on
                self._on_error()
                log.exception("owner's extra tick failed")

    def start(self) -> None:
        """Start the scheduler (one run immediately: start-up catch-up) and the extra ticks."""
        self.scheduler.start()
        self._extra.start()

    def alive(self) -> bool:
        """Whether the scheduler and the extra ticks' worker run."""
        return bool(self.scheduler.running) and self._extra.is_alive()

    def shutdown(self) -> None:
        """Wait for the running ticks, then stop."""
        self._stopping = True
        self._again.set()
        if self._extra.is_alive():
            self._extra.join(EXTRA_TICK_JOIN_S)
            if self._extra.is_alive():
                log.error("the owner's extra tick did not end within %.0f s", EXTRA_TICK_JOIN_S)
        if self.scheduler.running:
            self.scheduler.shutdown(wait=True)
