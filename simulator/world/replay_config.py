"""What a replay replays and how it reaches the controller (docs/ARCHITECTURE.md, the replay).

`ReplayConfig` holds the series, the controller's profile, the broker, the hours to decide and
the step timing; `replay_config` builds it from the controller's own settings, so both sides
agree on the broker, the site and the timing; `decided_range` turns `--start`/`--end` into the
hours to decide. `FeedFaults` is where the fault schedule plugs in without the world
importing it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from controller.core.home import ARBITRAGE_RULE, HomeBattery
from controller.core.home_energy import HomeEnergy, require_reads_every
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries
from controller.core.prints import IntervalStamp
from controller.core.profiles import Profile, get_profile, require_live, with_reserve
from controller.core.slots import DEFAULT_TIMING, SlotTiming
from controller.core.timestamps import HOUR_S, parse_iso_utc
from controller.settings import ControllerSettings, MqttSettings
from controller.wire.messages import HOME_INTERVAL_S
from simulator.world.comed_api import Fault

__all__ = ["FeedFaults", "ReplayConfig", "decided_range", "replay_config"]


class FeedFaults(Protocol):
    """The injection point for price-feed faults: the world never imports the fault schedule.

    `fault_for` answers, for a request during decided hour `offset`, the misbehaving answer to
    serve instead (None: answer normally). `answer` is the honest answer, `first_attempt_utc`
    maps a decided-hour offset to the simulated time of its first attempt.
    """

    def fault_for(
        self,
        offset: int,
        params: dict[str, str],
        answer: Callable[[dict[str, str], float | None], tuple[int, str]],
        now_utc: float,
        first_attempt_utc: Callable[[int], float],
    ) -> Fault | None:
        """The fault to serve, if any."""
        ...


@dataclass
class ReplayConfig:
    """What to replay and where the controller finds it."""

    series: HourlyPriceSeries
    profile: Profile
    mqtt: MqttSettings
    topic_prefix: str
    first_index: int
    last_index: int
    ledger_path: Path
    summary_path: Path | None = None
    state_dir: Path | None = None
    http_host: str = "127.0.0.1"
    http_port: int = 0
    hour_timeout_s: float = 10.0
    attempt_offsets_s: tuple[int, ...] = (120, 840)
    """Simulated clock messages per hour: HH:02, then HH:14 (the controller's decide-by)."""
    attempt_wait_s: float = 2.0
    """Real seconds to wait at most after an attempt that is not the last; the controller's
    `…/sim/ack` for it (its tick is over, no command: pending) ends the wait at once."""
    interval_stamp: IntervalStamp = "end"
    progress: bool = True
    client_id: str = "rtp-battery-replay"
    faults: FeedFaults | None = None
    """Price-feed faults to serve (simulator/faults plugs in here; process faults are the fault
    harness's job)."""
    day_ahead: HourlyPriceSeries | None = None
    """Day-ahead prices to serve on `rrtp/ServletFeed` (needed by day-ahead profiles)."""
    prints: PrintSeries | None = None
    """Real 5-minute prints to serve (a 5-minute `--prices` file); `series` is then their
    hourly means. Without them the API serves twelve equal prints per hour of `series`."""
    timing: SlotTiming = DEFAULT_TIMING
    """The `5min` cadence's timing model (the controller's settings): the API reveals each
    print `publication_delay_s` after its interval ends, and each slot's clock attempts start
    `decision_delay_s` after the slot starts."""
    slot_decide_by_s: int = 150
    """The controller's `schedule.slot_decide_by_s`: the slot's last clock attempt."""
    home_load: HomeEnergy | None = None
    """The home the simulated battery sits in (`simulator replay --load FILE`): each step's
    command is carried out within the profile's rules on that step's net load
    (core/home.py), and every state reports the home's last metered 5-minute intervals."""

    def __post_init__(self) -> None:
        require_live(self.profile, "the replay")
        if self.profile.home is not None and self.home_load is None:
            raise ValueError(
                f"profile {self.profile.name} is a battery behind the meter: give the replay "
                "the home's load (--load FILE, docs/HOME.md)"
            )
        if self.home_load is not None:
            require_reads_every(self.home_load, HOME_INTERVAL_S, "the simulated Powerwall's meter")

    @property
    def home_battery(self) -> HomeBattery | None:
        """The battery behind the meter, when the replay has a home (export "full" for a
        profile with nothing behind the meter: its commands then move what they always do)."""
        if self.home_load is None:
            return None
        rule = self.profile.home or ARBITRAGE_RULE
        return HomeBattery(self.profile.battery, rule, self.profile.cadence)

    @property
    def slot_mode(self) -> bool:
        """True when the controller's profile decides inside the hour (5 or 15 minutes): the
        replay then steps its steps in lockstep, not hours."""
        return self.profile.cadence.decides_inside_the_hour

    def step_attempts_s(self) -> tuple[int, ...]:
        """Offsets from a step's start of its simulated clock messages."""
        if self.slot_mode:
            return (self.timing.decision_delay_s, self.slot_decide_by_s)
        return self.attempt_offsets_s


def replay_config(
    settings: ControllerSettings,
    series: HourlyPriceSeries,
    first_index: int,
    last_index: int,
    ledger_path: Path,
    **options: Any,
) -> ReplayConfig:
    """A replay on the controller's own settings (same broker, credentials, site, profile)."""
    return ReplayConfig(
        series=series,
        profile=with_reserve(
            get_profile(settings.policy.resolved_profile()), settings.battery.reserve_percent
        ),
        timing=settings.slot_timing(),
        slot_decide_by_s=settings.schedule.slot_decide_by_s,
        mqtt=settings.mqtt,
        topic_prefix=settings.topic_prefix,
        first_index=first_index,
        last_index=last_index,
        ledger_path=ledger_path,
        client_id=f"rtp-battery-replay-{settings.site_id}",
        **options,
    )


def decided_range(
    series: HourlyPriceSeries, start: str | None, end: str | None, history_hours: int
) -> tuple[int, int]:
    """Indices [first, last) of the hours to decide between ISO UTC `start` and `end`.

    A day (`2024-06-01`) means its UTC midnight; the first `history_hours` hours are the
    observation's history and are never decided. ValueError when nothing is left.
    """

    def index(text: str | None, default: int) -> int:
        if text is None:
            return default
        moment = parse_iso_utc(text if "T" in text else f"{text}T00:00:00Z")
        return max(0, min(len(series), -(-(moment - series.start_utc) // HOUR_S)))

    first = max(index(start, history_hours), history_hours)
    last = index(end, len(series))
    if last <= first:
        raise ValueError(
            f"nothing to replay: --start/--end select no hour after the first "
            f"{history_hours} (history) hours of {series.name}"
        )
    return first, last
