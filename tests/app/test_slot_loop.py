"""`ControlLoop.tick(now)` at the 5-minute cadence on real SQLite stores, real HTTP (the ComEd
stand-in revealing each print a publication delay after its interval), a real da5 bundle.
Slot by slot, it decides what the offline rollout decides.

A second test takes ComEd away while an hour settles: its slots' rewards wait for the feed and
are booked at the hour's full mean, as a run without the outage books them.

(The battery state comes from a stand-in object here; the MQTT path is the next step.)
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from controller.core.cadence import FIVE_MINUTES
from controller.core.intra_hour import slot_rollout
from controller.core.profiles import get_profile
from controller.core.slots import DEFAULT_TIMING, SLOT_S
from controller.model.loader import Sb3DqnPolicy
from simulator.shared_data import REPO_ROOT
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.training.slot_table import slot_policy_decide
from simulator.world.comed_api import Fault
from tests.intra_hour_market import spiky_market
from tests.slot_stack import (
    PROFILE,
    battery_state,
    loop_on_stand_in,
    run_da5_fit_model,
    slot_rewards,
)


def test_slot_ticks_decide_what_the_offline_rollout_decides(tmp_path: Path) -> None:
    market = spiky_market(hours=110, seed=12)
    assert market.day_ahead is not None
    run = SlotAgentRun("da5", market, (48, 80), (80, 100), seed=3, steps=2000, eval_every=1000)
    train_slot_agent(run, tmp_path / "bundle")
    policy = Sb3DqnPolicy.load(tmp_path / "bundle", PROFILE)
    first, last = 100, 104
    offline = slot_rollout(
        market, PROFILE.battery, slot_policy_decide(run.builder(), policy.forward), first, last
    )
    clock = {"t": 0.0}
    loop, source, server = loop_on_stand_in(tmp_path, market, policy, PROFILE, clock)
    try:
        live = []
        for i in range((last - first) * 12):
            slot_start = market.hour_start_utc(first) + i * SLOT_S
            clock["t"] = float(DEFAULT_TIMING.decision_utc(slot_start))
            now = datetime.fromtimestamp(clock["t"], UTC)
            source.state = battery_state(float(offline.charge_before_kwh.ravel()[i]), now)
            result = loop.tick(now)
            assert result.decision is not None, result.pending_detail
            assert result.decision.reason == "policy", result.decision.detail
            assert result.decision.valid_until_utc == slot_start + SLOT_S
            live.append(int(result.decision.action))
        np.testing.assert_array_equal(live, offline.actions.ravel())
        assert len(set(live)) > 1
    finally:
        server.stop()


def test_an_hour_settles_only_once_the_feed_has_delivered_it(tmp_path: Path) -> None:
    """ComEd is down from the last print of hour 100 until hour 102 has begun: hour 100 must
    not be booked on its 11 prints when it would settle; once the feed is back the poll
    fetches the missing print and the hour is booked as a run without the outage books it."""
    market = spiky_market(hours=110, seed=12)
    bundle = REPO_ROOT / "models" / "da5-fit"
    profile = get_profile("da5-fit")
    policy = Sb3DqnPolicy.load(bundle, profile)
    hour_100 = market.hour_start_utc(100)
    outage = (hour_100 + 3600 + 30, hour_100 + 2 * 3600 + 300 + 30)  # ticks it covers
    rewards = {}
    for name in ("outage", "no_outage"):
        clock = {"t": 0.0}

        def fault(
            params: dict[str, str], clock: dict[str, float] = clock, name: str = name
        ) -> Fault | None:
            down = name == "outage" and outage[0] <= clock["t"] <= outage[1]
            return Fault(status=503) if down else None

        work = tmp_path / name
        work.mkdir()
        loop, source, server = loop_on_stand_in(work, market, policy, profile, clock, fault)
        try:
            for i in range(2 * 12 + 3):  # hour 100, hour 101, slots 0–2 of hour 102
                slot_start = hour_100 + i * SLOT_S
                clock["t"] = float(DEFAULT_TIMING.decision_utc(slot_start))
                now = datetime.fromtimestamp(clock["t"], UTC)
                source.state = battery_state(5.0, now)
                decided = loop.tick(now).decision is not None  # pending while ComEd is down
                assert decided or (name == "outage" and outage[0] <= clock["t"] <= outage[1])
                if name == "outage" and clock["t"] == outage[1]:
                    # without the outage, hour 100 settles at this tick; here it must wait
                    assert slot_rewards(work, hour_100, hour_100 + 3600) == [None] * 12
        finally:
            server.stop()
        rewards[name] = slot_rewards(work, hour_100, hour_100 + 3600)
    assert None not in rewards["no_outage"] and len(rewards["no_outage"]) == 12
    assert rewards["outage"] == rewards["no_outage"]


def test_a_whole_chicago_day_is_judged_against_perfect_foresight(tmp_path: Path) -> None:
    """Once the last hour of a whole Chicago day has settled, the metrics hold its P&L (the
    ledger's rewards) and what perfect foresight would have earned from its first charge on
    the same slot battery — never less than the controller did."""
    from controller.core.hindsight import hindsight_cents

    market = spiky_market(hours=80, seed=7)
    # Jun 3 (hours 48–71), then until hour 71 has settled
    loop = run_da5_fit_model(tmp_path, market, 48, 25 * 12 + 3)
    registry = loop.metrics.registry  # type: ignore[attr-defined]
    day_start = market.hour_start_utc(48)
    assert registry.get_sample_value("rtp_battery_day_start_timestamp_seconds") == day_start
    pnl = registry.get_sample_value("rtp_battery_day_pnl_cents")
    best = registry.get_sample_value("rtp_battery_day_perfect_foresight_cents")
    booked = slot_rewards(tmp_path, day_start, day_start + 24 * 3600)
    assert len(booked) == 288 and None not in booked
    assert pnl == pytest.approx(sum(booked), abs=1e-9)  # type: ignore[arg-type]
    billed = market.billed_cents_per_kwh
    profile = get_profile("da5-fit")
    expected = hindsight_cents(profile.battery, billed[47], billed[48:72], 0.0, FIVE_MINUTES)
    assert best == pytest.approx(expected, abs=1e-6)
    assert best >= pnl - 1e-9
