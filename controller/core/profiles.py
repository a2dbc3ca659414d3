"""Named profiles: a battery spec, an observation spec and trainer settings — an *agent*.

`paper` is the paper's MDP bit for bit and the default for reproductions. `tod` (experiment)
adds the local hour of day and a weekend flag. `hist` observes history only, scaled, with a plan
hint on a 7-day-median forecast; `da-nohint` adds the published day-ahead prices; `da` (the
bundled model) adds a plan hint on them (observation.py says what each feature is). `lossy` is a
realistic battery (90 % round trip, 1 ¢/kWh cycle cost, 10 % reserve) that exercises the general
code paths, and `da-lossy` is the `da` agent for it; their DP is still exact (the reachable set
stays finite, see optimum.py). A bundle records its profile; the daemon serves it only with
the same observation spec and battery.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from controller.core.battery import PAPER_BATTERY, BatterySpec
from controller.core.observation import (
    DAY_AHEAD_NO_HINT_OBSERVATION,
    DAY_AHEAD_OBSERVATION,
    HIST_OBSERVATION,
    PAPER_OBSERVATION,
    TOD_OBSERVATION,
    ObservationSpec,
)

LOSSY_BATTERY = BatterySpec(
    round_trip_efficiency=0.9, cycle_cost_cents_per_kwh=1.0, reserve_kwh=1.35
)


@dataclass(frozen=True)
class Profile:
    """Everything that defines an MDP variant."""

    name: str
    battery: BatterySpec
    observation: ObservationSpec
    training: dict[str, Any] = field(default_factory=dict)
    """Trainer settings that differ from the paper's protocol (the fast trainer's DqnSettings)."""


PROFILES: dict[str, Profile] = {
    "paper": Profile("paper", PAPER_BATTERY, PAPER_OBSERVATION),
    "tod": Profile("tod", PAPER_BATTERY, TOD_OBSERVATION),
    "lossy": Profile("lossy", LOSSY_BATTERY, PAPER_OBSERVATION),
    "hist": Profile("hist", PAPER_BATTERY, HIST_OBSERVATION),
    "da": Profile("da", PAPER_BATTERY, DAY_AHEAD_OBSERVATION),
    "da-nohint": Profile("da-nohint", PAPER_BATTERY, DAY_AHEAD_NO_HINT_OBSERVATION),
    "da-lossy": Profile("da-lossy", LOSSY_BATTERY, DAY_AHEAD_OBSERVATION),
}


def get_profile(name: str) -> Profile:
    """Profile by name, with the valid names in the error."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; choose one of {sorted(PROFILES)}") from None
