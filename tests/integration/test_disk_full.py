"""A full disk never stops control (issue 20, item 6): the real stack (mosquitto, HTTP on
127.0.0.1, SB3) with its state dir on a real tmpfs that the test fills to the last byte.

The price cache is expendable: its failed commit is counted and the tick goes on. The ledger
is not: a decision it cannot record must not drive the battery, so the step idles with reason
`storage_error` — in the command, the decision record, the metrics and the status — and that
idle is recorded once the disk has room again. On the old loop the first failed commit raised
`sqlite3.OperationalError: database or disk is full` out of every tick: no decision at all.
"""

from __future__ import annotations

import contextlib
import errno
import json
import subprocess
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import pytest

from controller.core.prints import PricePoint
from tests.conftest import Broker, Subscriber, wait_until
from tests.loop_stack import JUNE_10, Clock, make_stack


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 4 MiB tmpfs (skipped where this user may not mount one)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(disk)],
        capture_output=True,
        check=False,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def _fill(disk: Path) -> Path:
    """Write a file until the tmpfs refuses more (ENOSPC): not one byte is left."""
    filler = disk / "filler"
    with filler.open("wb", buffering=0) as file, contextlib.suppress(OSError):
        while True:
            file.write(b"\0" * 4096)
    with pytest.raises(OSError) as full:
        (disk / "probe").write_bytes(b"\0" * 4096)
    assert full.value.errno == errno.ENOSPC
    return filler


def test_a_full_disk_idles_the_step_says_why_and_records_it_once_there_is_room(
    small_disk: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
    recorded: list[PricePoint],
) -> None:
    stack = make_stack(
        small_disk,
        mosquitto,
        subscriber,
        smoke_bundle,
        recorded,
        Clock(JUNE_10 + timedelta(minutes=2)),
    )
    try:
        filler = _fill(small_disk)  # the state dir's files exist; not one byte more fits
        hour = JUNE_10
        stack.clock.now = hour + timedelta(minutes=14)  # the decide-by minute
        stack.publish_state(5.0)
        result = stack.loop.tick(stack.clock.now)  # raised sqlite3.OperationalError before
        assert result.decision is not None and result.published
        decision = result.decision
        assert (decision.reason, decision.action.wire_name) == ("storage_error", "idle")
        topic = f"{stack.prefix}/battery/command"
        wait_until(lambda: subscriber.last(topic) is not None, 5, "the command")
        command = json.loads(subscriber.last(topic) or b"{}")
        assert command["action"] == "idle" and command["reason"] == "storage_error"
        assert command["decision_id"].endswith(":storage-error")
        name = "rtp_battery_storage_failures_total"
        assert (stack.metric(name, store="ledger") or 0) >= 1
        assert (stack.metric(name, store="prices") or 0) >= 1  # the cache failed first
        counted = stack.metric("rtp_battery_decisions_total", action="idle", reason="storage_error")
        assert counted == 1
        stack.parts.publish_status(stack.clock.now)
        status = f"{stack.prefix}/controller/status"
        wait_until(
            lambda: b"storage_error" in (subscriber.last(status) or b""), 5, "the status saying why"
        )
        assert stack.parts.ledger.get(int(hour.timestamp())) is None  # not recorded: no room

        stack.clock.now += timedelta(minutes=1)  # a retry, with room again
        filler.unlink()
        again = stack.loop.tick(stack.clock.now)
        stored = stack.parts.ledger.get(int(hour.timestamp()))
        assert stored is not None and stored.reason == "storage_error"
        assert stored.decision_id == result.decision.decision_id
        assert again.decision == stored and again.published
    finally:
        stack.close()


def test_a_full_disk_under_a_forced_mode_idles_once_and_books_the_idle(
    small_disk: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    smoke_bundle: Path,
    recorded: list[PricePoint],
) -> None:
    """The policy's decision is recorded, then the owner forces `charge` and the disk fills:
    the owner's decision cannot be recorded, so the step idles — counted once however many
    ticks follow — and once there is room the idle is booked as the step's last owner's
    command (the battery ran it), after which the owner's `charge` takes over."""
    from controller.wire.messages import parse_mode_request

    start = JUNE_10 + timedelta(minutes=2)
    stack = make_stack(small_disk, mosquitto, subscriber, smoke_bundle, recorded, Clock(start))
    try:
        stack.publish_state(5.0)
        assert stack.loop.tick(stack.clock.now).decision is not None  # the policy's, recorded
        owner = stack.loop.owner
        assert owner is not None
        stack.clock.now += timedelta(minutes=1)
        owner.change(parse_mode_request(b"charge"), stack.clock.epoch())
        filler = _fill(small_disk)
        topic = f"{stack.prefix}/battery/command"
        for _ in range(3):
            stack.clock.now += timedelta(minutes=1)
            assert stack.loop.tick(stack.clock.now).published  # the idle, not the charge
            wait_until(
                lambda: b"storage_error" in (subscriber.last(topic) or b""), 5, "the idle command"
            )
        command = json.loads(subscriber.last(topic) or b"{}")
        assert command["action"] == "idle"
        counted = stack.metric("rtp_battery_decisions_total", action="idle", reason="storage_error")
        assert counted == 1
        stack.parts.publish_status(stack.clock.now)
        status = f"{stack.prefix}/controller/status"
        wait_until(
            lambda: b"storage_error" in (subscriber.last(status) or b""), 5, "the status saying why"
        )

        filler.unlink()
        stack.clock.now += timedelta(minutes=1)
        stack.loop.tick(stack.clock.now)
        step = int(JUNE_10.timestamp())
        booked = stack.parts.ledger.owner_published_between(step, step + 3600)
        assert booked[step].action.wire_name == "charge"  # the owner's mode is back in force
        idle_id = command["decision_id"]
        idle = stack.parts.ledger.owner_decision(idle_id)
        # the owner's table keeps no reason: the id and the detail say what it was
        assert idle is not None and idle.action.wire_name == "idle"
        assert idle_id.endswith(":storage-error") and "could not record" in idle.detail
        assert stack.parts.ledger.owner_is_published(idle_id)
    finally:
        stack.close()
