"""Hostile and careless inputs on the real stack (mosquitto, HTTP on 127.0.0.1, SQLite, SB3):
spoofed battery states, implausible prints, metrics before the first decision.

Uses the control-loop stack of test_control_loop.py (injected clock, real parts).
"""

from __future__ import annotations

import json
import math
from datetime import timedelta
from pathlib import Path

import pytest

from controller.core.prints import PricePoint
from tests.conftest import Broker, Subscriber, run_cli, wait_until
from tests.loop_stack import JUNE_10, Clock, Stack, make_stack  # `stack`: tests/conftest.py


def _raw_state(stack: Stack, **fields: object) -> None:
    state = {
        "schema": 1,
        "charge_kwh": 5.0,
        "capacity_kwh": 13.5,
        "max_energy_per_hour_kwh": 5.0,
        "mode": "idle",
        "as_of_utc": stack.clock.now.isoformat().replace("+00:00", "Z"),
    } | fields
    stack.subscriber.publish(f"{stack.prefix}/battery/state", json.dumps(state))


def _rejected(stack: Stack) -> float:
    return stack.metric("rtp_battery_battery_state_rejected_total") or 0.0


@pytest.mark.parametrize(
    "fields",
    [
        {"charge_kwh": 20.0, "capacity_kwh": 25.0},  # the payload's own capacity is not trusted
        {"charge_kwh": 5.0, "capacity_kwh": 25.0},  # a different battery
        {"max_energy_per_hour_kwh": 50.0},
    ],
    ids=["charge-above-profile", "capacity-far-off", "power-far-off"],
)
def test_a_spoofed_battery_state_is_rejected_and_the_hour_idles_stale(
    stack: Stack, fields: dict[str, object]
) -> None:
    _raw_state(stack, **fields)
    wait_until(lambda: _rejected(stack) == 1, 5, "the rejection to be counted")
    assert stack.parts.link is not None and stack.parts.link.latest_state() is None
    assert stack.loop.tick(stack.clock.now).decision is None  # pending until HH:14
    stack.clock.now += timedelta(minutes=12)
    result = stack.loop.tick(stack.clock.now)
    assert result.decision is not None and result.decision.reason == "stale_battery_state"


def test_a_gateway_reporting_a_slightly_different_capacity_is_accepted(stack: Stack) -> None:
    stack.publish_state(5.0)  # a known-good state first
    _raw_state(stack, charge_kwh=13.2, capacity_kwh=13.2, max_energy_per_hour_kwh=4.9)
    link = stack.parts.link
    assert link is not None
    wait_until(lambda: (s := link.latest_state()) is not None and s.charge_kwh == 13.2, 5, "state")
    result = stack.loop.tick(stack.clock.now)
    assert result.decision is not None and result.decision.reason == "policy"
    assert result.decision.charge_kwh == 13.2 and _rejected(stack) == 0


def test_a_state_stamped_in_2099_never_counts_as_fresh(stack: Stack) -> None:
    _raw_state(stack, as_of_utc="2099-01-01T00:00:00Z")
    wait_until(lambda: _rejected(stack) == 1, 5, "the rejection to be counted")
    stack.clock.now += timedelta(minutes=12)
    result = stack.loop.tick(stack.clock.now)
    assert result.decision is not None and result.decision.reason == "stale_battery_state"
    assert "no battery state" in result.decision.detail


def test_prints_stamped_in_the_future_are_refused_like_states_from_the_future(
    stack: Stack, caplog: pytest.LogCaptureFixture
) -> None:
    """A price source two days ahead of this host's clock: its newer prints are refused,
    counted and logged once; stored, they made the price data's age negative (-1,728,165 s)."""
    stack.server.now_utc = lambda: stack.clock.epoch() + 2 * 86400
    stack.publish_state(5.0)
    for minutes in (0, 2):
        stack.clock.now += timedelta(minutes=minutes)
        stack.loop.tick(stack.clock.now)
    newest = stack.parts.store.newest_print_utc()
    assert newest is not None and newest <= stack.clock.epoch() + 300
    failures = "rtp_battery_price_fetch_failures_total"
    assert (stack.metric(failures, kind="future_prints") or 0) >= 1
    assert sum("in the future of" in r.getMessage() for r in caplog.records) == 1
    age = stack.metric("rtp_battery_price_data_age_seconds")
    assert age is not None and age >= 0


def test_an_older_battery_state_never_replaces_a_fresher_one(stack: Stack) -> None:
    """A delayed or replayed state must not roll the charge back (issue 20, item 12)."""
    stack.publish_state(9.0)
    older = stack.clock.now - timedelta(minutes=5)
    _raw_state(stack, charge_kwh=1.0, as_of_utc=older.isoformat().replace("+00:00", "Z"))
    wait_until(lambda: _rejected(stack) == 1, 5, "the older state refused")
    link = stack.parts.link
    assert link is not None
    state = link.latest_state()
    assert state is not None and state.charge_kwh == 9.0


def test_a_failed_command_publish_is_logged_once_until_one_succeeds(
    stack: Stack, caplog: pytest.LogCaptureFixture
) -> None:
    """Failed publishes were counted but never logged (issue 20, item 12)."""
    stack.publish_state(5.0)
    session = stack.parts.session
    assert session is not None
    session.client.disconnect()  # the broker link goes away: every publish now fails
    wait_until(lambda: not session.connected.is_set(), 5, "disconnected")
    for minutes in (0, 2, 2):
        stack.clock.now += timedelta(minutes=minutes)
        assert not stack.loop.tick(stack.clock.now).published
    assert sum("could not publish the command" in r.getMessage() for r in caplog.records) == 1
    assert stack.metric("rtp_battery_commands_published_total", result="failed") == 3


def test_a_deleted_ledger_is_started_afresh_with_a_warning(
    stack: Stack, tmp_path: Path, smoke_bundle: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """A state dir that was used before gets a fresh ledger loudly, not silently."""
    from controller.daemon import build
    from controller.settings import load_settings

    stack.publish_state(5.0)
    assert stack.loop.tick(stack.clock.now).decision is not None
    state_dir = tmp_path / "state"  # the stack's
    stack.parts.ledger.close()
    for suffix in ("", "-wal", "-shm"):
        (state_dir / f"ledger.sqlite3{suffix}").unlink(missing_ok=True)
    model = {"model_dir": str(smoke_bundle)}
    parts = build(
        load_settings(None, site_id="test", state_dir=state_dir, policy=model), with_bus=False
    )
    parts.close()
    warnings = [r.getMessage() for r in caplog.records if "no ledger at" in r.getMessage()]
    assert len(warnings) == 1 and "prices.sqlite3" in warnings[0]


def test_repeated_rejections_are_counted_each_but_logged_once(
    stack: Stack, caplog: pytest.LogCaptureFixture
) -> None:
    for _ in range(3):
        _raw_state(stack, charge_kwh=20.0)
    wait_until(lambda: _rejected(stack) == 3, 5, "three rejections")
    assert sum("battery state rejected" in r.getMessage() for r in caplog.records) == 1


def test_the_charge_metric_follows_every_state_message_before_any_decision(stack: Stack) -> None:
    assert math.isnan(stack.metric("rtp_battery_battery_charge_kwh") or 0.0)
    stack.publish_state(7.25)
    assert stack.metric("rtp_battery_battery_charge_kwh") == 7.25
    age = stack.metric("rtp_battery_battery_state_age_seconds")
    assert age is not None and not math.isnan(age)
    assert stack.parts.ledger.all() == []


def test_day_ahead_prices_known_is_not_exported_for_a_profile_without_day_ahead(
    stack: Stack,
) -> None:
    body = stack.parts.metrics.registry.collect()
    assert "rtp_battery_day_ahead_prices_known" not in {m.name for m in body}


def test_one_implausible_print_is_dropped_alone_and_the_hour_still_decides(
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
    recorded: list[PricePoint],
) -> None:
    hour = JUNE_10 + timedelta(hours=3)
    previous_hour_ms = int((hour - timedelta(minutes=30)).timestamp()) * 1000
    points = [
        PricePoint(p.millis_utc, 1000.1) if p.millis_utc == previous_hour_ms else p
        for p in recorded
    ]
    s = make_stack(
        tmp_path, mosquitto, subscriber, smoke_bundle, points, Clock(hour + timedelta(minutes=2))
    )
    try:
        s.publish_state(0.0)
        result = s.loop.tick(s.clock.now)
        assert result.decision is not None and result.decision.reason == "policy"
        assert all(p is not None and p < 1000 for p in result.decision.prices_cents_per_kwh)
        s.loop.tick(s.clock.now + timedelta(minutes=2))  # the next poll sees the print again
        assert s.metric("rtp_battery_price_prints_dropped_total") == 1
        assert s.metric("rtp_battery_price_fetch_failures_total", kind="malformed") == 0
    finally:
        s.close()


@pytest.mark.parametrize("charge", ["nan", "-5", "100", "inf"])
def test_decide_once_refuses_an_impossible_charge_as_a_usage_error(
    charge: str, tmp_path: Path, smoke_bundle: Path
) -> None:
    config = tmp_path / "c.toml"
    config.write_text(f'state_dir = "{tmp_path}"\n[policy]\nmodel_dir = "{smoke_bundle}"\n')
    proc = run_cli(
        "controller", "decide-once", "--config", str(config), "--dry-run", f"--charge-kwh={charge}"
    )
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and out == "", err
    assert "--charge-kwh" in err and "Traceback" not in err


def test_an_absurd_print_already_in_the_price_store_gives_policy_error(stack: Stack) -> None:
    stack.publish_state(5.0)
    now_utc = stack.clock.now.timestamp()
    stack.loop.refresher.refresh_prices(
        int(now_utc) // 3600 * 3600, now_utc
    )  # the store has the prints
    hour_ago_ms = int(now_utc - 62 * 60) // 300 * 300_000
    with stack.parts.store._db.transaction() as conn:  # what a corrupted store holds
        conn.execute(
            "UPDATE prints SET price_cents_per_kwh = 1e308 WHERE millis_utc = ?", (hour_ago_ms,)
        )
        conn.execute("DELETE FROM hourly")
    result = stack.loop.tick(stack.clock.now)
    assert result.decision is not None
    assert (result.decision.action.wire_name, result.decision.reason) == ("idle", "policy_error")
    assert "absurd" in result.decision.detail
