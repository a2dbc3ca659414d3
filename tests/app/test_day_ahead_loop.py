"""The control loop with the bundled day-ahead model, on the real stack (injected clock).

The ComEd stand-in serves the recorded 5-minute feed and the day-ahead feed (tomorrow's prices
from 16:30 Chicago time). Checked: what is fetched and stored when, that the observation is the
one built offline from the CSVs, and the guardrails when the day-ahead feed fails.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from controller.app.publisher import TickResult
from controller.core.day_ahead import WINDOW_HOURS, day_ahead_window
from controller.core.observation import ObservationBuilder
from controller.core.prints import PricePoint
from controller.core.profiles import get_profile
from controller.model.bundle import read_manifest
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import load_price_file
from simulator.shared_data import REPO_ROOT
from simulator.world.comed_api import Fault, load_text_recording
from tests.conftest import Broker, Subscriber
from tests.loop_stack import Clock, Stack, make_stack

DEFAULT_MODEL = REPO_ROOT / "models" / "da-hourly"
JUNE_10 = datetime(2024, 6, 10, 5, tzinfo=UTC)  # local midnight, America/Chicago (CDT)


StackFactory = Callable[..., Stack]


@pytest.fixture
def make(
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    comed_raw_2024: Path,
    comed_da_2024_csv: Path,
) -> Iterator[StackFactory]:
    """Build the stack with an optional fault hook on the ComEd stand-in; closed at teardown."""
    built: list[Stack] = []

    def build(fault: object = None) -> Stack:
        points: list[PricePoint] = load_text_recording(comed_raw_2024)
        stack = make_stack(
            tmp_path,
            mosquitto,
            subscriber,
            DEFAULT_MODEL,
            points,
            Clock(JUNE_10 + timedelta(minutes=2)),
            fault=fault,
            day_ahead=load_price_file(comed_da_2024_csv),
        )
        built.append(stack)
        return stack

    yield build
    for stack in built:
        stack.close()


@pytest.fixture
def stack(make: StackFactory) -> Stack:
    return make()


def _tick_at(stack: Stack, local_hour: int, minute: int = 2, charge: float = 5.0) -> TickResult:
    stack.clock.now = JUNE_10 + timedelta(hours=local_hour, minutes=minute)
    stack.publish_state(charge)
    return stack.loop.tick(stack.clock.now)


def test_day_ahead_observation_is_the_offline_one_before_and_after_publication(
    stack: Stack, comed_da_2024_csv: Path
) -> None:
    profile = get_profile(read_manifest(DEFAULT_MODEL).profile)
    policy = Sb3DqnPolicy.load(DEFAULT_MODEL, profile)
    builder = ObservationBuilder(profile.observation, profile.battery)
    day_ahead = load_price_file(comed_da_2024_csv)
    store = stack.loop.day_ahead
    assert store is not None
    for local_hour, tomorrow_known in ((16, False), (17, True)):
        result = _tick_at(stack, local_hour)
        decision = result.decision
        assert decision is not None and decision.reason == "policy", decision
        hour_start = int((JUNE_10 + timedelta(hours=local_hour)).timestamp())
        live = store.store.window(hour_start, WINDOW_HOURS)
        offline = day_ahead_window(day_ahead, hour_start, WINDOW_HOURS)
        assert np.array_equal(live, offline, equal_nan=True)  # same prices, same mask
        assert np.isfinite(live[8]) == tomorrow_known  # 8 h after 16:00/17:00 is tomorrow
        assert store.store.has_day(hour_start + 86_400) == tomorrow_known
        obs = builder.build(np.array(decision.prices_cents_per_kwh), 5.0, hour_start, offline)
        assert decision.action == policy.decide(obs).action
        known = stack.metric("rtp_battery_day_ahead_prices_known")
        assert known == (31 if tomorrow_known else 8)  # 17:00–24:00 + tomorrow; 16:00–24:00


def test_day_ahead_feed_down_waits_then_idles_with_stale_day_ahead(make: StackFactory) -> None:
    def down(params: dict[str, str]) -> Fault | None:
        return Fault(503, "busy") if params.get("type", "").startswith("daynext") else None

    stack = make(down)
    early = _tick_at(stack, 9, minute=2)
    assert early.decision is None and "day-ahead" in early.pending_detail
    late = _tick_at(stack, 9, minute=14)
    assert late.decision is not None and late.published
    assert (late.decision.action.wire_name, late.decision.reason) == ("idle", "stale_day_ahead")
    failures = stack.metric("rtp_battery_price_fetch_failures_total", kind="unavailable")
    assert failures is not None and failures >= 2
    assert stack.metric("rtp_battery_day_ahead_prices_known") == 0


def test_tomorrow_not_published_waits_then_decides_on_what_is_known(make: StackFactory) -> None:
    def late_tomorrow(params: dict[str, str]) -> Fault | None:
        return Fault(200, "[]") if params.get("type") == "daynexttomorrow" else None

    stack = make(late_tomorrow)
    early = _tick_at(stack, 18, minute=2)
    assert early.decision is None and "not published" in early.pending_detail
    late = _tick_at(stack, 18, minute=14)
    assert late.decision is not None and late.decision.reason == "policy"
    assert stack.metric("rtp_battery_price_fetch_failures_total", kind="empty")
