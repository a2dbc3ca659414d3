"""`ControlLoop.tick(now)` on the real stack: mosquitto, HTTP on 127.0.0.1, SQLite, SB3.

The clock is injected: each test moves `clock.now` and calls `tick(now)`; nothing sleeps to
wait for time to pass (waits are only for real network deliveries).
"""

from __future__ import annotations

import itertools
import json
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest
import requests

from controller.app.owner_override import OwnerOverride
from controller.core import battery
from controller.core.accounting import step_reward_cents
from controller.core.actions import Action
from controller.core.observation import build_observation
from controller.core.prints import PricePoint
from controller.core.profiles import PROFILES
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import load_price_file
from controller.stores.owner_mode import OwnerModeFile
from controller.wire.messages import parse_command, parse_mode_request
from simulator.world.comed_api import Fault
from tests.conftest import Broker, Subscriber, wait_until
from tests.loop_stack import JUNE_10, Clock, Stack, make_stack

PAPER = PROFILES["paper"]


def test_normal_day_decides_every_hour_exactly_like_offline_evaluation(
    stack: Stack, comed_rt_2024_csv: Path, smoke_bundle: Path
) -> None:
    offline_prices = load_price_file(comed_rt_2024_csv)
    policy = Sb3DqnPolicy.load(smoke_bundle, PAPER)
    charge = 0.0
    for hour in range(24):
        hour_start = JUNE_10 + timedelta(hours=hour)
        stack.clock.now = hour_start + timedelta(minutes=2)
        stack.publish_state(charge)
        result = stack.loop.tick(stack.clock.now)
        decision = result.decision
        assert decision is not None and result.new and result.published
        assert decision.reason == "policy", decision.detail
        # the same decision from the offline series through the offline path
        index = offline_prices.index_of(int(hour_start.timestamp()))
        obs = build_observation(
            PAPER.observation, offline_prices.prices_cents_per_kwh[:index], charge
        )
        assert np.allclose(
            decision.prices_cents_per_kwh,
            offline_prices.prices_cents_per_kwh[index - 48 : index],
            atol=5e-5,
        )
        assert decision.action == policy.decide(obs).action
        wait_until(
            lambda d=decision: (
                (c := stack.command()) is not None and c["decision_id"] == d.decision_id
            ),
            5,
            "command delivery",
        )
        command = parse_command(stack.subscriber.last(f"{stack.prefix}/battery/command") or b"")
        assert command.hour_start_utc == hour_start
        assert command.valid_until_utc == hour_start + timedelta(hours=1)
        assert command.action == decision.action.wire_name
        charge = battery.step(PAPER.battery, charge, decision.action).charge_kwh
    decisions = stack.parts.ledger.all()
    assert len(decisions) == 24 and len({d.decision_id for d in decisions}) == 24
    assert stack.metric("rtp_battery_decisions_total", action="idle", reason="policy") is not None
    total = sum(
        stack.metric("rtp_battery_decisions_total", action=a, reason="policy") or 0
        for a in ("idle", "charge", "discharge")
    )
    assert total == 24


def test_rerun_for_the_same_hour_republishes_the_same_decision(stack: Stack) -> None:
    stack.publish_state(0.0)
    first = stack.loop.tick(stack.clock.now)
    stack.publish_state(13.5)  # a different charge would change a fresh decision's inputs
    stack.clock.now += timedelta(minutes=20)
    again = stack.loop.tick(stack.clock.now)
    assert first.decision == again.decision and not again.new and again.published
    assert len(stack.parts.ledger.all()) == 1
    wait_until(
        lambda: stack.subscriber.count(f"{stack.prefix}/battery/command") >= 2,
        5,
        "republished command",
    )
    ids = {
        json.loads(m)["decision_id"]
        for m in stack.subscriber.messages[f"{stack.prefix}/battery/command"]
    }
    assert ids == {first.decision.decision_id}  # type: ignore[union-attr]


def test_no_battery_state_idles_with_stale_battery_state(stack: Stack) -> None:
    pending = stack.loop.tick(stack.clock.now)  # before the decide-by minute: not the decision
    assert pending.decision is None and "no battery state" in pending.pending_detail
    assert stack.parts.ledger.all() == [] and stack.command() is None
    stack.clock.now += timedelta(minutes=12)  # HH:14
    result = stack.loop.tick(stack.clock.now)
    assert result.decision is not None
    assert (result.decision.action, result.decision.reason) == (Action.IDLE, "stale_battery_state")
    wait_until(lambda: stack.command() is not None, 5, "command")
    assert stack.command()["reason"] == "stale_battery_state"  # type: ignore[index]


def test_old_battery_state_idles_with_stale_battery_state(stack: Stack) -> None:
    stack.publish_state(5.0, as_of=stack.clock.now - timedelta(hours=1))
    assert stack.loop.tick(stack.clock.now).decision is None  # pending until HH:14
    stack.clock.now += timedelta(minutes=12)
    result = stack.loop.tick(stack.clock.now)
    assert result.decision is not None and result.decision.reason == "stale_battery_state"
    assert "4320 s old" in result.decision.detail


def test_a_battery_state_that_arrives_after_a_pending_tick_decides_by_policy(
    stack: Stack,
) -> None:
    assert stack.loop.tick(stack.clock.now).decision is None  # HH:02, no state yet
    stack.publish_state(5.0)
    result = stack.loop.tick(stack.clock.now + timedelta(minutes=2))
    assert result.decision is not None and result.decision.reason == "policy"


def test_incomplete_prices_are_pending_until_the_deadline_then_idle(
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
    recorded: list[PricePoint],
) -> None:
    hour = JUNE_10 + timedelta(hours=3)
    held_back = {
        p.millis_utc
        for p in recorded
        if hour - timedelta(minutes=30) < datetime.fromtimestamp(p.epoch_s, UTC) <= hour
    }
    points = [p for p in recorded if p.millis_utc not in held_back]  # last hour half missing
    s = make_stack(
        tmp_path, mosquitto, subscriber, smoke_bundle, points, Clock(hour + timedelta(minutes=2))
    )
    try:
        s.publish_state(0.0)
        pending = s.loop.tick(s.clock.now)
        assert pending.decision is None and "incomplete" in pending.pending_detail
        assert s.command() is None and s.parts.ledger.all() == []
        s.clock.now = hour + timedelta(minutes=14)
        s.publish_state(0.0)
        final = s.loop.tick(s.clock.now)
        assert final.decision is not None and final.decision.reason == "stale_prices"
        assert "1 of 48 hourly prices missing" in final.decision.detail
        assert final.decision.action is Action.IDLE and final.published
        # an hour later the half-missing hour has settled: its 6 prints are all it will get,
        # and their mean (what PJM bills) goes into the window instead of 48 idle hours
        s.clock.now = hour + timedelta(hours=1, minutes=2)
        s.publish_state(0.0)
        after = s.loop.tick(s.clock.now)
        assert after.decision is not None and after.decision.reason == "policy"
        kept = [
            p
            for p in points
            if hour - timedelta(hours=1) < datetime.fromtimestamp(p.epoch_s, UTC) <= hour
        ]
        assert len(kept) == 6
        settled = after.decision.prices_cents_per_kwh[-2]
        assert settled == pytest.approx(np.mean([p.price_cents_per_kwh for p in kept]))
    finally:
        s.close()


def _dst_points(day: datetime) -> list[PricePoint]:
    start = int((day - timedelta(days=3)).timestamp()) * 1000
    return [PricePoint(start + 300_000 * k, round(2.5 + np.sin(k / 40), 3)) for k in range(288 * 5)]


@pytest.mark.parametrize("local_day,hours", [("2025-03-09", 23), ("2025-11-02", 25)])
def test_dst_days_decide_each_real_hour_once(
    local_day: str,
    hours: int,
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
) -> None:
    from zoneinfo import ZoneInfo

    chicago = ZoneInfo("America/Chicago")
    day = datetime.fromisoformat(local_day).replace(tzinfo=chicago)
    next_day = (day + timedelta(days=1, hours=2)).replace(hour=0)
    s = make_stack(
        tmp_path, mosquitto, subscriber, smoke_bundle, _dst_points(day), Clock(day.astimezone(UTC))
    )
    try:
        now = day.astimezone(UTC) + timedelta(minutes=2)
        while now < next_day.astimezone(UTC):
            s.clock.now = now
            s.publish_state(0.0)
            result = s.loop.tick(now)
            assert result.decision is not None and result.decision.reason == "policy"
            now += timedelta(hours=1)
        decided = s.parts.ledger.all()
        local_hours = [datetime.fromtimestamp(d.hour_start_utc, chicago) for d in decided]
        assert len(decided) == hours
        assert len({d.hour_start_utc for d in decided}) == hours
        assert all(
            b.hour_start_utc - a.hour_start_utc == 3600 for a, b in itertools.pairwise(decided)
        )
        assert {h.date().isoformat() for h in local_hours} == {local_day}
    finally:
        s.close()


BAD_FEEDS = {
    "empty_array": (Fault(200, "[]"), "empty"),
    "html": (Fault(200, "<html><body>Down for maintenance</body></html>"), "malformed"),
    "servlet_text": (Fault(200, "Servlet Feed 2.95-SGalertsSync"), "malformed"),
    "malformed_json": (Fault(200, '[{"millisUTC":"1718000000000","price":"2'), "malformed"),
    "n/a_price": (Fault(200, '[{"millisUTC":"1718000100000","price":"n/a"}]'), "malformed"),
    "http_500": (Fault(500, "Internal Server Error"), "unavailable"),
    "timeout": (Fault(200, "[]", delay_s=1.0), "unavailable"),
}


@pytest.mark.parametrize("name", list(BAD_FEEDS))
def test_bad_feed_is_counted_and_idles_safely(
    name: str,
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
    recorded: list[PricePoint],
) -> None:
    fault, kind = BAD_FEEDS[name]
    s = make_stack(
        tmp_path,
        mosquitto,
        subscriber,
        smoke_bundle,
        recorded,
        Clock(JUNE_10 + timedelta(minutes=14)),
        fault=lambda params: fault,
    )
    try:
        s.publish_state(5.0)
        result = s.loop.tick(s.clock.now)
        assert result.decision is not None
        assert (result.decision.action, result.decision.reason) == (Action.IDLE, "stale_prices")
        assert s.metric("rtp_battery_price_fetch_failures_total", kind=kind) >= 1  # type: ignore[operator]
        wait_until(lambda: s.command() is not None, 5, "safe command")
        assert s.command()["action"] == "idle"  # type: ignore[index]
        assert s.parts.store.newest_print_utc() is None  # nothing half-applied
    finally:
        s.close()


def test_bad_feed_after_good_history_recovers_next_hour(stack: Stack) -> None:
    stack.publish_state(0.0)
    assert stack.loop.tick(stack.clock.now).decision.reason == "policy"  # type: ignore[union-attr]
    stack.server.fault = lambda params: Fault(503, "busy")
    stack.clock.now += timedelta(hours=1, minutes=12)
    stack.publish_state(0.0)
    outage = stack.loop.tick(stack.clock.now).decision
    assert outage is not None and outage.reason == "stale_prices"
    stack.server.fault = None
    stack.clock.now += timedelta(hours=1)
    stack.publish_state(0.0)
    recovered = stack.loop.tick(stack.clock.now).decision
    assert recovered is not None and recovered.reason == "policy"


@pytest.mark.parametrize("price", ["-12.5", "370"])
def test_negative_prices_and_a_370_cent_spike_are_valid_data(
    price: str,
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
    recorded: list[PricePoint],
) -> None:
    hour = JUNE_10 + timedelta(hours=5)
    last_hour_ms = {
        p.millis_utc
        for p in recorded
        if hour - timedelta(hours=1) < datetime.fromtimestamp(p.epoch_s, UTC) <= hour
    }
    points = [
        PricePoint(p.millis_utc, float(price)) if p.millis_utc in last_hour_ms else p
        for p in recorded
    ]
    s = make_stack(
        tmp_path, mosquitto, subscriber, smoke_bundle, points, Clock(hour + timedelta(minutes=2))
    )
    try:
        s.publish_state(5.0)
        decision = s.loop.tick(s.clock.now).decision
        assert decision is not None and decision.reason == "policy"
        assert decision.prices_cents_per_kwh[-1] == pytest.approx(float(price))
        assert s.metric("rtp_battery_price_cents_per_kwh") == pytest.approx(float(price))
    finally:
        s.close()


def test_bad_state_payloads_are_rejected_counted_and_keep_the_last_good_one(stack: Stack) -> None:
    stack.publish_state(8.5)
    topic = f"{stack.prefix}/battery/state"
    for payload in (
        b"not json",
        b'{"schema":1}',
        b'{"schema":1,"charge_kwh":99,'
        b'"capacity_kwh":13.5,"max_energy_per_hour_kwh":5,"mode":"idle",'
        b'"as_of_utc":"2024-06-10T05:00:00Z"}',
    ):
        stack.subscriber.publish(topic, payload)
    wait_until(
        lambda: stack.metric("rtp_battery_battery_state_rejected_total") == 3, 5, "three rejections"
    )
    assert stack.parts.link.latest_state().charge_kwh == 8.5  # type: ignore[union-attr]


def test_metrics_endpoint_serves_the_named_series(stack: Stack) -> None:
    stack.publish_state(0.0)
    stack.loop.tick(stack.clock.now)
    _, port = stack.parts.metrics.serve("127.0.0.1", 0)
    body = requests.get(f"http://127.0.0.1:{port}/metrics", timeout=5).text
    for name in (
        "rtp_battery_price_cents_per_kwh",
        "rtp_battery_price_hour_start_timestamp_seconds",
        "rtp_battery_price_data_age_seconds",
        "rtp_battery_battery_charge_kwh",
        "rtp_battery_decisions_total",
        "rtp_battery_decision_latency_seconds_bucket",
        "rtp_battery_price_fetch_failures_total",
        "rtp_battery_mqtt_connected 1.0",
        "rtp_battery_last_decision_timestamp_seconds",
        "rtp_battery_model_info",
        "rtp_battery_mark_to_market_pnl_cents",
    ):
        assert name in body, name
    age = stack.metric("rtp_battery_price_data_age_seconds")
    assert age is not None and 0 <= age <= 300  # the clock is the injected one


def test_mark_to_market_uses_the_core_reward(stack: Stack) -> None:
    charge = 0.0
    for hour in range(6):
        stack.clock.now = JUNE_10 + timedelta(hours=hour, minutes=2)
        stack.publish_state(charge)
        decision = stack.loop.tick(stack.clock.now).decision
        assert decision is not None
        charge = battery.step(PAPER.battery, charge, decision.action).charge_kwh
    decisions = stack.parts.ledger.all()
    expected = 0.0
    for past, nxt in itertools.pairwise(decisions):
        p_now, p_before = nxt.prices_cents_per_kwh[-1], nxt.prices_cents_per_kwh[-2]
        assert past.charge_kwh is not None and p_now is not None and p_before is not None
        expected += past.charge_kwh * (p_now - p_before)
    assert stack.metric("rtp_battery_mark_to_market_pnl_cents") == pytest.approx(expected)


def test_an_up_to_date_store_asks_only_for_the_prints_since_its_newest_hour(
    stack: Stack,
) -> None:
    stack.publish_state(0.0)
    assert stack.loop.tick(stack.clock.now).decision is not None
    first = stack.server.requests[0]
    assert first == {"type": "5minutefeed"}  # an empty store reads the 24-hour live feed
    stack.server.requests.clear()
    stack.clock.now += timedelta(hours=1)
    stack.publish_state(0.0)
    decided = stack.loop.tick(stack.clock.now)
    assert decided.decision is not None and decided.decision.reason == "policy"
    (recent,) = [r for r in stack.server.requests if r.get("type") == "5minutefeed"]
    assert (recent["datestart"], recent["dateend"]) == ("202406100000", "202406100102")
    stack.server.requests.clear()
    stack.clock.now += timedelta(hours=3)  # an outage: the store is 3 hours behind
    stack.publish_state(0.0)
    assert stack.loop.tick(stack.clock.now).decision is not None
    assert stack.server.requests[0] == {"type": "5minutefeed"}


def test_an_owners_override_is_its_own_decision_and_its_action_is_booked(stack: Stack) -> None:
    """The policy decides the hour first (its row stays); a forced mode then publishes the
    owner's decision with a new id, the hour is booked as the owner's (its reward from the
    owner's action: with the paper battery's lossless mark-to-market every action of an hour
    books the same, so this checks the step, not a difference), and back in `auto` the next
    hour is the policy's again."""
    owner = stack.loop.owner
    assert owner is not None
    stack.publish_state(6.0)
    policy = stack.loop.tick(stack.clock.now).decision
    assert policy is not None
    forced = Action.DISCHARGE if policy.action is Action.CHARGE else Action.CHARGE
    stack.clock.now += timedelta(minutes=10)
    owner.change(parse_mode_request(forced.wire_name.encode()), stack.clock.epoch())
    assert stack.loop.publish_owner(stack.clock.epoch())
    wait_until(lambda: (c := stack.command()) and c["reason"] == "owner_override", 5, "override")
    command = stack.command()
    assert command is not None and command["action"] == forced.wire_name
    assert command["decision_id"] != policy.decision_id
    assert stack.parts.ledger.get(policy.hour_start_utc) == policy  # first decision wins
    assert not stack.loop.publish_owner(stack.clock.epoch())  # published once
    assert (
        stack.metric(
            "rtp_battery_decisions_total", action=forced.wire_name, reason="owner_override"
        )
        == 1
    )

    stack.clock.now = JUNE_10 + timedelta(hours=1, minutes=1)
    owner.change(parse_mode_request(b"auto"), stack.clock.epoch())
    stack.publish_state(battery.step(PAPER.battery, 6.0, forced).charge_kwh)
    nxt = stack.loop.tick(stack.clock.now).decision
    assert nxt is not None and nxt.reason == "policy"
    wait_until(lambda: (c := stack.command()) and c["decision_id"] == nxt.decision_id, 5, "policy")
    ((run, reward),) = stack.parts.ledger.booked_between(policy.hour_start_utc, nxt.hour_start_utc)
    assert run.reason == "owner_override" and run.action is forced
    price, before = nxt.prices_cents_per_kwh[-1], nxt.prices_cents_per_kwh[-2]
    assert price is not None and before is not None
    result = battery.step(PAPER.battery, 6.0, forced)
    expected = step_reward_cents(PAPER.battery, 6.0, result, price, before)
    assert reward == pytest.approx(expected)


def test_back_to_auto_before_the_policy_decides_idles_then_follows_it(stack: Stack) -> None:
    """A forced `charge` at HH:00:30, `auto` a minute later: the battery must not go on
    charging until the policy's first tick — it idles, and the policy's decision then arrives
    as one more owner's decision carrying the policy's action."""
    owner = stack.loop.owner
    assert owner is not None
    hour = int(JUNE_10.timestamp())
    owner.change(parse_mode_request(b"charge"), hour + 30.0)
    assert stack.loop.publish_owner(hour + 30.0)
    owner.change(parse_mode_request(b"auto"), hour + 90.0)
    assert stack.loop.needs_tick(datetime.fromtimestamp(hour + 90, UTC))
    assert stack.loop.publish_owner(hour + 90.0)
    wait_until(lambda: (c := stack.command()) and c["action"] == "idle", 5, "idle")
    command = stack.command()
    assert command is not None and command["reason"] == "owner_override"
    stack.clock.now = JUNE_10 + timedelta(minutes=2)
    stack.publish_state(6.0)
    policy = stack.loop.tick(stack.clock.now).decision
    assert policy is not None and policy.reason == "policy"
    wait_until(
        lambda: (c := stack.command()) and c["decision_id"].endswith(str(int(hour + 90))),
        5,
        "the policy's action",
    )
    command = stack.command()
    assert command is not None and command["action"] == policy.action.wire_name
    assert not stack.loop.owner_pending(stack.clock.now)


def test_owner_decisions_outlive_a_deleted_mode_file(stack: Stack, tmp_path: Path) -> None:
    """The mode file gone (revision 0 again) does not hide the step's owner's decisions: the
    step stays booked as the owner's and its command is not the policy's stale one."""
    owner = stack.loop.owner
    assert owner is not None
    stack.publish_state(6.0)
    policy = stack.loop.tick(stack.clock.now).decision
    assert policy is not None
    forced = "idle" if policy.action is not Action.IDLE else "charge"
    owner.change(parse_mode_request(forced.encode()), stack.clock.epoch())
    assert stack.loop.publish_owner(stack.clock.epoch())
    owner.file.path.unlink()
    fresh = OwnerOverride("test", stack.parts.ledger, OwnerModeFile(tmp_path / "none"), 3600)
    stack.loop.owner = fresh
    assert fresh.mode.revision == 0
    resumed = fresh.wanted(policy.hour_start_utc, stack.clock.epoch() + 60, policy)
    assert resumed is not None and resumed.action is policy.action  # a new id: accepted
    assert stack.loop.accountant.owner_runs(policy.hour_start_utc, policy.hour_start_utc + 1) == {
        policy.hour_start_utc: Action.from_wire_name(forced)
    }
