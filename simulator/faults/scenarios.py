"""The fault matrix: one scenario per row, shared by the CI suite and the benchmark."""

from __future__ import annotations

from dataclasses import dataclass

from simulator.faults.schedule import API_FAULTS, FaultSchedule, FaultSpec

__all__ = ["FAULT_HOUR", "SCENARIOS", "Scenario"]

FAULT_HOUR = 10  # decided-hour offset where each scenario's fault starts


@dataclass(frozen=True)
class Scenario:
    """A named schedule and the decided hours it is expected to turn into guardrail idles."""

    name: str
    schedule: FaultSchedule
    expected_affected: tuple[int, ...]
    fetch_failure_kind: str | None = None


def _api(kind: str, hours: int, failure: str | None, shift: int = 0) -> Scenario:
    fault = FaultSpec(kind, FAULT_HOUR, hours)
    affected = tuple(range(FAULT_HOUR + shift, FAULT_HOUR + hours))
    return Scenario(kind, FaultSchedule([fault]), affected, failure)


def _process(kind: str, seconds: float = 0.0) -> Scenario:
    return Scenario(kind, FaultSchedule([FaultSpec(kind, FAULT_HOUR, 1, seconds)]), ())


SCENARIOS: list[Scenario] = [
    _api("http_500", 3, "unavailable"),
    _api("timeout", 2, "unavailable"),
    _api("html", 2, "malformed"),
    _api("empty", 2, "empty"),
    _api("truncated", 2, "malformed"),
    _api("missing_intervals", 2, None),
    # a frozen feed still shows the hour before the freeze complete: one hour later effect
    _api("frozen", 3, None, shift=1),
    _process("controller_kill"),
    _process("battery_kill"),
    _process("broker_restart", seconds=2.0),
    _process("controller_pause", seconds=4.0),
]
assert {s.name for s in SCENARIOS} >= set(API_FAULTS)
