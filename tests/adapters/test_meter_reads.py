"""The bridge's 5-minute meter reads from polled power: energy over each interval, a gap where
the samples do not cover it, and a sample that is no power never counted."""

from __future__ import annotations

import pytest

from controller.adapters.powerwall.bridge import PowerwallBridge
from controller.adapters.powerwall.meter_reads import MeterReads
from controller.wire.messages import parse_state
from tests.adapters.powerwall_recording import RecordingGateway

T0 = 1_719_853_200  # 2024-07-01T17:00:00Z, a 5-minute mark


def test_each_interval_is_the_energy_of_its_samples() -> None:
    reads = MeterReads(poll_s=30)
    for k in range(0, 21):  # 17:00 … 17:10, every 30 s: 1.2 kW, then 2.4 kW after 17:05
        reads.add(T0 + 30 * k, 1200.0 if k <= 10 else 2400.0, 300.0)
    assert [end for end, _, _ in reads.reads] == [T0 + 300, T0 + 600]
    (_, load1, pv1), (_, load2, _) = reads.reads
    assert load1 == pytest.approx(0.1)  # 1.2 kW for 5 minutes
    assert pv1 == pytest.approx(0.025)
    assert load2 == pytest.approx(0.2)


def test_a_poorly_covered_interval_is_a_gap_and_a_bad_sample_restarts() -> None:
    reads = MeterReads(poll_s=30)
    reads.add(T0 + 120, 1000.0, 0.0)  # starts 2 minutes in: 17:00–17:05 is not covered
    for k in range(5, 21):
        reads.add(T0 + 30 * k, 1000.0, 0.0)
    assert [end for end, _, _ in reads.reads] == [T0 + 600]  # only 17:05–17:10
    reads.add(T0 + 630, float("nan"), 0.0)  # no power: the integration restarts
    reads.add(T0 + 660, -5.0, 0.0)  # a negative load is no load
    for k in range(23, 41):
        reads.add(T0 + 30 * k, 1000.0, -3.0)  # an inverter's draw at night: solar 0
    ends = [end for end, _, _ in reads.reads]
    assert T0 + 900 not in ends  # 17:10–17:15 lost most of its samples
    assert T0 + 1200 in ends and reads.reads[-1][2] == 0.0


@pytest.mark.parametrize("lost_s", [30, 150, 270])
def test_one_lost_poll_costs_its_seconds_not_the_interval(lost_s: int) -> None:
    """A gateway that does not answer one poll (a timeout) leaves the interval at 80 % or more:
    dropping it would idle the daemon for an hour (`stale_home_load`)."""
    reads = MeterReads(poll_s=30)
    for k in range(0, 21):
        reads.add(T0 + 30 * k, None if 30 * k == lost_s else 1200.0, 0.0)
    assert [end for end, _, _ in reads.reads] == [T0 + 300, T0 + 600]
    assert reads.reads[0][1] == pytest.approx(0.1)  # the mean of what was sampled


def test_the_bridge_reports_its_reads_on_the_state() -> None:
    gateway = RecordingGateway()
    bridge = PowerwallBridge(gateway, "mode", 13.5, 5.0, 20.0, poll_s=30)  # type: ignore[arg-type]
    for k in range(0, 21):
        state = bridge.poll(T0 + 30 * k)
    assert state is not None
    parsed = parse_state(state.to_json())  # what the daemon receives passes its checks
    assert [i.load_kwh for i in parsed.home_intervals] == [0.1, 0.1]
    gateway.load_w = None  # the gateway answers nothing: no read is made up
    for k in range(21, 41):
        state = bridge.poll(T0 + 30 * k)
    assert state is not None and len(state.home_intervals) == 2
    assert bridge.meter_fault is not None


def test_a_state_carries_only_the_last_two_hours_of_reads() -> None:
    """After gaps the kept reads reach back further than two hours; a state with one of those
    would be refused whole by the daemon (`home_intervals` within two hours of `as_of_utc`)."""
    reads = MeterReads(poll_s=30)
    for k in range(0, 101):  # 50 minutes of reads
        reads.add(T0 + 30 * k, 1200.0, 0.0)
    gap_end = T0 + 3000 + 7800  # then the gateway's meter silent for two hours and ten minutes
    for k in range(0, 11):
        reads.add(gap_end + 30 * k, 600.0, 0.0)
    now = gap_end + 300
    ends = [int(r["interval_end_utc"].timestamp()) for r in reads.intervals(now)]  # type: ignore[attr-defined]
    assert ends == [now]  # the reads before the gap are more than two hours old
    assert len(reads.reads) > 1


def test_a_clock_that_steps_back_drops_the_reads_after_it() -> None:
    reads = MeterReads(poll_s=30)
    for k in range(0, 31):
        reads.add(T0 + 30 * k, 1200.0, 0.0)
    assert [end for end, _, _ in reads.reads] == [T0 + 300, T0 + 600, T0 + 900]
    reads.add(T0 + 450, 1200.0, 0.0)  # back by 7.5 minutes
    assert [end for end, _, _ in reads.reads] == [T0 + 300]
    for k in range(1, 31):
        reads.add(T0 + 450 + 30 * k, 1200.0, 0.0)
    ends = [end for end, _, _ in reads.reads]
    assert ends == sorted(set(ends))  # no interval twice
