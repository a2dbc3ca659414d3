"""The replay's ComEd-compatible API: the prices it serves, up to the simulated now.

`comed_api_for` wires the HTTP stand-in (simulator/world/comed_api.py) to a replay: its "now"
is the replay's simulated clock, its prints are the replayed series' (`served_prints`), at
5-minute cadence each one revealed `publication_delay_s` after its interval ends, and the
fault schedule, when there is one, answers instead for the decided hour the replay is on
(docs/ARCHITECTURE.md, the replay).
"""

from __future__ import annotations

from collections.abc import Callable

from controller.core.prices import HourlyPriceSeries
from controller.core.prints import IntervalStamp, PricePoint
from controller.core.timestamps import FIVE_MINUTES_S
from simulator.world.comed_api import ComedApiServer, Fault, FaultHook
from simulator.world.replay_config import FeedFaults, ReplayConfig

__all__ = ["comed_api_for", "prints_for_hours", "served_prints"]


def prints_for_hours(
    series: HourlyPriceSeries, interval_stamp: IntervalStamp = "end"
) -> list[PricePoint]:
    """Twelve equal 5-minute prints per hour whose mean is exactly the hourly price."""
    offset_s = FIVE_MINUTES_S if interval_stamp == "end" else 0
    points: list[PricePoint] = []
    for index in range(len(series)):
        price = float(series.prices_cents_per_kwh[index])
        start = series.hour_start_utc(index)
        points.extend(
            PricePoint((start + offset_s + k * FIVE_MINUTES_S) * 1000, price) for k in range(12)
        )
    return points


def served_prints(config: ReplayConfig) -> list[PricePoint]:
    """What the replay's ComEd API serves: the real prints when it has them (stamped as the
    controller's `interval_stamp` expects), else twelve equal prints per hour."""
    if config.prints is None:
        return prints_for_hours(config.series, config.interval_stamp)
    shift_ms = FIVE_MINUTES_S * 1000 if config.interval_stamp == "start" else 0
    return [
        PricePoint(p.millis_utc - shift_ms, p.price_cents_per_kwh) for p in config.prints.points()
    ]


def comed_api_for(
    config: ReplayConfig, now_utc: Callable[[], float], decided_offset: Callable[[], int]
) -> ComedApiServer:
    """The API (bound, not yet serving) for a replay whose simulated now is `now_utc()` and
    whose current decided hour is `decided_offset()` hours after its first."""
    api = ComedApiServer(
        served_prints(config),
        now_utc=now_utc,
        host=config.http_host,
        port=config.http_port,
        day_ahead=config.day_ahead,
        interval_stamp=config.interval_stamp,
        publication_delay_s=config.timing.publication_delay_s if config.slot_mode else 0.0,
    )
    if config.profile.observation.needs_day_ahead and config.day_ahead is None:
        raise ValueError(
            f"profile {config.profile.name!r} observes day-ahead prices: give the replay "
            "the day-ahead series (--day-ahead FILE; for a day-ahead-priced series, the "
            "same file as --prices)"
        )
    if config.faults is not None:
        api.fault = _fault_hook(config, config.faults, api, now_utc, decided_offset)
    return api


def _fault_hook(
    config: ReplayConfig,
    faults: FeedFaults,
    api: ComedApiServer,
    now_utc: Callable[[], float],
    decided_offset: Callable[[], int],
) -> FaultHook:
    def first_attempt_utc(offset: int) -> float:
        """The decided hour's first clock attempt (its first slot's, at 5 minutes)."""
        c = config
        return float(c.series.hour_start_utc(c.first_index + offset) + c.step_attempts_s()[0])

    def hook(params: dict[str, str]) -> Fault | None:
        return faults.fault_for(decided_offset(), params, api.answer, now_utc(), first_attempt_utc)

    return hook
