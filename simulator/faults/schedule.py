"""Seeded fault schedules for the replay: what goes wrong, at which simulated hour.

A schedule is a JSON file `{"seed": S, "faults": [{"kind": K, "hour": H, "hours": N,
"seconds": X}, …]}`; `hour` counts decided hours from the replay's first (0-based).

Price-feed faults (applied by the replay's ComEd-compatible API while the simulated clock is
in the fault's hours): `http_500`, `timeout` (the answer comes after the controller's read
timeout), `html`, `empty` (`[]`), `truncated` (half a JSON body), `missing_intervals` (the hour
that just ended has only half its prints), `frozen` (the feed stops advancing at the fault's
start). Process faults (applied by the fault harness when the clock reaches the hour):
`broker_restart`, `controller_kill` (SIGKILL + restart), `battery_kill` (SIGKILL of the replay
process, which hosts the simulated battery, + restart), `controller_pause` (SIGSTOP for
`seconds`, then SIGCONT).
"""

from __future__ import annotations

import json
import random
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from controller.core.timestamps import HOUR_S
from simulator.world.comed_api import Fault

__all__ = ["API_FAULTS", "DAY_AHEAD_FAULTS", "FaultSchedule", "FaultSpec"]

API_FAULTS = ("http_500", "timeout", "html", "empty", "truncated", "missing_intervals", "frozen")
PROCESS_FAULTS = ("broker_restart", "controller_kill", "battery_kill", "controller_pause")
DAY_AHEAD_FAULTS = ("day_ahead_down",)
"""The day-ahead feed answers HTTP 500 (the 5-minute API is fine)."""
TIMEOUT_DELAY_S = 1.5


@dataclass(frozen=True)
class FaultSpec:
    """One fault."""

    kind: str
    hour: int
    hours: int = 1
    seconds: float = 0.0

    def __post_init__(self) -> None:
        kinds = API_FAULTS + PROCESS_FAULTS + DAY_AHEAD_FAULTS
        if self.kind not in kinds:
            raise ValueError(f"unknown fault kind {self.kind!r}; expected one of {kinds}")
        if self.hour < 0 or self.hours < 1 or self.seconds < 0:
            raise ValueError(f"fault {self.kind}: hour >= 0, hours >= 1, seconds >= 0")

    def covers(self, offset: int) -> bool:
        """Whether decided hour `offset` is inside the fault."""
        return self.hour <= offset < self.hour + self.hours


@dataclass
class FaultSchedule:
    """A list of faults (and the seed that generated it, if any)."""

    faults: list[FaultSpec] = field(default_factory=list)
    seed: int | None = None

    @classmethod
    def load(cls, path: Path) -> FaultSchedule:
        """Read and validate a schedule file."""
        data = json.loads(path.read_text(encoding="utf-8"))
        return cls([FaultSpec(**f) for f in data.get("faults", [])], data.get("seed"))

    def dump(self, path: Path) -> None:
        """Write the schedule file."""
        path.write_text(
            json.dumps({"seed": self.seed, "faults": [asdict(f) for f in self.faults]}, indent=2)
        )

    def api_fault_at(self, offset: int, day_ahead: bool = False) -> FaultSpec | None:
        """The 5-minute (or, with `day_ahead`, day-ahead) feed fault covering hour `offset`."""
        kinds = DAY_AHEAD_FAULTS if day_ahead else API_FAULTS
        return next((f for f in self.faults if f.kind in kinds and f.covers(offset)), None)

    def fault_for(
        self,
        offset: int,
        params: dict[str, str],
        answer: Answer,
        now_utc: float,
        first_attempt_utc: Callable[[int], float],
    ) -> Fault | None:
        """The replay's `FeedFaults` injection point: the fault covering this request."""
        day_ahead = params.get("type", "").startswith("daynext")
        spec = self.api_fault_at(offset, day_ahead)
        if spec is None:
            return None
        return api_fault(spec, params, answer, now_utc, first_attempt_utc(spec.hour))

    def process_faults_at(self, offset: int) -> list[FaultSpec]:
        """Process faults to perform when hour `offset` begins."""
        return [f for f in self.faults if f.kind in PROCESS_FAULTS and f.hour == offset]

    @classmethod
    def random(cls, seed: int, n_hours: int, n_api: int = 24, n_process: int = 8) -> FaultSchedule:
        """A soak schedule: faults spread over the run, at least two days apart where they can."""
        rng = random.Random(seed)
        faults = []
        slots = sorted(rng.sample(range(48, n_hours - 48), n_api + n_process))
        kinds = [rng.choice(API_FAULTS) for _ in range(n_api)] + [
            rng.choice(PROCESS_FAULTS) for _ in range(n_process)
        ]
        rng.shuffle(kinds)
        for hour, kind in zip(slots, kinds, strict=True):
            hours = rng.choice([1, 2, 3, 6, 26]) if kind in API_FAULTS else 1
            seconds = (
                rng.choice([2.0, 5.0]) if kind in ("controller_pause", "broker_restart") else 0.0
            )
            faults.append(FaultSpec(kind, hour, hours, seconds))
        return cls(_without_overlaps(faults), seed)


def _without_overlaps(faults: list[FaultSpec]) -> list[FaultSpec]:
    kept: list[FaultSpec] = []
    for fault in faults:
        if all(fault.hour >= k.hour + k.hours + 2 for k in kept):
            kept.append(fault)
    return kept


Answer = Callable[[dict[str, str], float | None], tuple[int, str]]


def api_fault(
    spec: FaultSpec, params: dict[str, str], answer: Answer, now_utc: float, fault_start_utc: float
) -> Fault:
    """The misbehaving answer for a request during `spec`."""
    if spec.kind in ("http_500", "day_ahead_down"):
        return Fault(500, "Internal Server Error")
    if spec.kind == "timeout":
        return Fault(200, "[]", delay_s=TIMEOUT_DELAY_S)
    if spec.kind == "html":
        return Fault(
            200, "<html><head><title>Maintenance</title></head><body>Back soon</body></html>"
        )
    if spec.kind == "empty":
        return Fault(200, "[]")
    if spec.kind == "frozen":
        return Fault(*answer(params, fault_start_utc))
    status, body = answer(params, None)
    if spec.kind == "truncated":
        return Fault(status, body[: len(body) // 2])
    # missing_intervals: the hour that just ended keeps only every other print
    hour_end_ms = int(now_utc - now_utc % HOUR_S) * 1000
    rows = json.loads(body)
    kept = [
        r
        for r in rows
        if not (
            hour_end_ms - HOUR_S * 1000 < int(r["millisUTC"]) <= hour_end_ms
            and (int(r["millisUTC"]) // 300_000) % 2
        )
    ]
    return Fault(status, json.dumps(kept))
