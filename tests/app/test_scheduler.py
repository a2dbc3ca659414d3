"""Scheduler: UTC cron attempts, once per real hour across both 2025 DST changes; events
become metrics. Fire times are computed from the trigger, never waited for."""

from __future__ import annotations

import itertools
from datetime import UTC, datetime, timedelta

import pytest
from apscheduler.events import EVENT_JOB_ERROR, EVENT_JOB_MISSED, JobExecutionEvent

from controller.app.scheduler import (
    attempt_minutes,
    build_scheduler,
    event_listener,
    hourly_trigger,
)
from controller.app.settings import ScheduleSettings
from controller.core.timestamps import CHICAGO


def _fire_times(start: datetime, end: datetime, schedule: ScheduleSettings) -> list[datetime]:
    trigger = hourly_trigger(schedule)
    times, previous, now = [], None, start
    while True:
        fire = trigger.get_next_fire_time(previous, now)
        if fire is None or fire >= end:
            return times
        times.append(fire)
        previous, now = fire, fire + timedelta(seconds=1)


def test_attempt_minutes_end_at_the_deadline() -> None:
    assert attempt_minutes(ScheduleSettings()) == [2, 4, 6, 8, 10, 12, 14]
    assert attempt_minutes(
        ScheduleSettings(first_attempt_minute=3, retry_every_minutes=5, decide_by_minute=15)
    ) == [3, 8, 13, 15]


@pytest.mark.parametrize("local_day,hours", [("2025-03-09", 23), ("2025-11-02", 25)])
def test_first_attempt_fires_once_per_real_hour_on_dst_days(local_day: str, hours: int) -> None:
    schedule = ScheduleSettings()
    day = datetime.fromisoformat(local_day).replace(tzinfo=CHICAGO)
    end = (day + timedelta(days=1, hours=3)).replace(hour=0)
    fires = _fire_times(day.astimezone(UTC), end.astimezone(UTC), schedule)
    first_attempts = [f for f in fires if f.minute == 2]
    assert len(first_attempts) == hours
    assert all(b - a == timedelta(hours=1) for a, b in itertools.pairwise(first_attempts))
    assert len(fires) == hours * len(attempt_minutes(schedule))


def test_job_options_follow_the_issue() -> None:
    scheduler = build_scheduler(lambda: None, ScheduleSettings(), lambda: None, lambda: None)
    job = scheduler.get_job("hourly-decision")
    assert job.misfire_grace_time == 900 and job.coalesce and job.max_instances == 1
    assert str(scheduler.timezone) == "UTC"


def test_errors_and_misfires_become_counts() -> None:
    counts = {"error": 0, "misfire": 0}
    listener = event_listener(
        lambda: counts.__setitem__("error", counts["error"] + 1),
        lambda: counts.__setitem__("misfire", counts["misfire"] + 1),
    )
    when = datetime(2025, 1, 1, tzinfo=UTC)
    listener(JobExecutionEvent(EVENT_JOB_MISSED, "hourly-decision", "default", when))
    listener(
        JobExecutionEvent(
            EVENT_JOB_ERROR, "hourly-decision", "default", when, exception=RuntimeError("boom")
        )
    )
    assert counts == {"error": 1, "misfire": 1}


def test_the_sim_clock_acknowledges_every_tick_that_sent_no_command() -> None:
    """The replay waits for a command, or for `…/sim/ack` instead of a fixed pause: the ack
    must come once a tick is over without a command, whether it was pending or raised."""
    from controller.app.scheduler import SimClockTicker
    from controller.wire.messages import SimClock

    ticker = SimClockTicker()
    ticked: list[datetime] = []
    done: list[tuple[datetime, int]] = []
    errors: list[int] = []

    def job(now: datetime) -> bool:
        ticked.append(now)
        if len(ticked) == 3:
            raise RuntimeError("boom")
        return len(ticked) == 1  # the first tick published its command, the second pended

    ticker.bind(job, lambda: errors.append(1), lambda now: done.append((now, len(ticked))))
    ticker.start()
    moments = [datetime(2024, 6, 1, h, 2, tzinfo=UTC) for h in (5, 6, 7)]
    for moment in moments:
        ticker.offer(SimClock.model_validate({"schema": 1, "now_utc": moment}))
    ticker.shutdown()
    assert done == [(moments[1], 2), (moments[2], 3)]  # each after its own tick
    assert errors == [1]


def test_apschedulers_info_lines_show_at_debug_only() -> None:
    """Two "Running job" lines a minute were 57 of 74 log lines in 20 minutes (issue 20)."""
    import logging

    from controller.cli.arguments import quiet_scheduler

    logger = logging.getLogger("apscheduler")
    before = logger.level
    try:
        logger.setLevel(logging.NOTSET)
        quiet_scheduler("INFO")
        executor = logging.getLogger("apscheduler.executors.default")
        assert not executor.isEnabledFor(logging.INFO)
        assert executor.isEnabledFor(logging.WARNING)  # a missed or failed tick still shows
        logger.setLevel(logging.NOTSET)
        quiet_scheduler("DEBUG")
        assert logger.level == logging.NOTSET
    finally:
        logger.setLevel(before)
