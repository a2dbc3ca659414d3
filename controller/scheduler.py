"""Hourly scheduling with APScheduler 3.11, in UTC (immune to DST by construction).

A cron job fires at minutes `first_attempt, first_attempt + retry, …, decide_by` past every UTC
hour. Each firing calls `tick` unless the hour is already decided and published; the tick
itself decides with the guardrail once `decide_by` has passed. `misfire_grace_time` lets a late
firing (suspend, pause) still run; `coalesce` turns a backlog into one run; `max_instances=1`
prevents overlapping ticks. Errors and misfires are logged and counted.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import UTC, datetime

from apscheduler.events import EVENT_JOB_ERROR, EVENT_JOB_MISSED, JobExecutionEvent
from apscheduler.schedulers.background import BackgroundScheduler
from apscheduler.triggers.cron import CronTrigger

from controller.settings import ScheduleSettings

log = logging.getLogger(__name__)
JOB_ID = "hourly-decision"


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


def hourly_trigger(schedule: ScheduleSettings) -> CronTrigger:
    """UTC cron trigger for the attempts."""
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
    job: Callable[[], None],
    schedule: ScheduleSettings,
    on_error: Callable[[], None],
    on_misfire: Callable[[], None],
    run_now: bool = True,
) -> BackgroundScheduler:
    """A started-later BackgroundScheduler with the hourly job (and one run at start-up)."""
    scheduler = BackgroundScheduler(timezone=UTC)
    scheduler.add_listener(event_listener(on_error, on_misfire), EVENT_JOB_ERROR | EVENT_JOB_MISSED)
    scheduler.add_job(
        job,
        hourly_trigger(schedule),
        id=JOB_ID,
        misfire_grace_time=schedule.misfire_grace_s,
        coalesce=True,
        max_instances=1,
        next_run_time=datetime.now(UTC) if run_now else None,
    )
    return scheduler
