"""Named profiles: a battery spec, an observation spec and trainer settings — an *agent*.

`paper` is the paper's MDP bit for bit and the default for reproductions. `tod` (experiment)
adds the local hour of day and a weekend flag. `hist` observes history only, scaled, with a plan
hint on a 7-day-median forecast; `da-nohint` adds the published day-ahead prices; `da` (the
hourly bundle `models/da-hourly`) adds a plan hint on them (observation.py says what each
feature is). `da5` decides every 5-minute slot on `da5-v1` (slot_observation.py), with a plan
hint from `nowcast_mpc`; `da5-fit` (the bundled default model) is `da5` with the hint on the
nowcast rule fitted to the decision on the train days; `da5-lossy` is `da5` for the lossy
battery; `da15-fit` is `da5-fit` deciding every 15 minutes (a rate-limited vendor API).
`da5-sdp` takes its hint from `sdp_mpc` on the bundle's deviation model, and `da5-model` has no
hint: a network trained on prints the deviation model simulates (both with 12-step returns: a
slot's worth shows within the hour it is billed in). `da5-home` is `da5` behind the meter with
export "none" (a Powerwall that covers the home's load and exports nothing): its rows add the
home's net load and the owner's rules, its hint is the home `nowcast_mpc` (core/home.py,
core/home_nowcast.py); it explores little and learns slowly (ε 0.05 → 0.02, lr 1e-5): full
exploration and SB3's lr undo the hint within 10,000 steps (benchmarks/home_agents.py);
`da5-home-sdp` takes its hint from the home `sdp_mpc` (core/home_sdp.py) on the bundle's
deviation model. `da-home` is `da5-home` deciding whole hours on hourly prices (each hour's
prints its billed mean: IntraHourMarket.from_hourly) — the bundle `rtp-battery savings` runs on
a year of hourly prices; it decides offline only (`Profile.live`: the daemon behind the meter
decides ComEd's 5-minute prints with `da5-home`). `lossy` is a realistic battery (90 % round
trip, 1 ¢/kWh cycle cost, 10 % reserve) that exercises the general code paths, and `da-lossy` is
the `da` agent for it; their DP is still exact (the reachable set stays finite, see optimum.py).
A bundle records its profile; the daemon serves it only with the same observation spec and
battery.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from controller.core.battery import PAPER_BATTERY, BatterySpec
from controller.core.cadence import FIFTEEN_MINUTES, FIVE_MINUTES, HOURLY, Cadence
from controller.core.home import HomeRule
from controller.core.observation import (
    DAY_AHEAD_NO_HINT_OBSERVATION,
    DAY_AHEAD_OBSERVATION,
    HIST_OBSERVATION,
    PAPER_OBSERVATION,
    TOD_OBSERVATION,
    ObservationSpec,
)
from controller.core.slot_observation import (
    DA5_FIT_OBSERVATION,
    DA5_HOME_OBSERVATION,
    DA5_HOME_SDP_OBSERVATION,
    DA5_MODEL_OBSERVATION,
    DA5_OBSERVATION,
    DA5_SDP_OBSERVATION,
    DA15_FIT_OBSERVATION,
    DA_HOME_OBSERVATION,
    SlotObservationSpec,
)

__all__ = [
    "HOME_TRAINING",
    "LOSSY_BATTERY",
    "PROFILES",
    "DqnSettings",
    "Profile",
    "get_profile",
    "require_live",
    "with_reserve",
]

LOSSY_BATTERY = BatterySpec(
    round_trip_efficiency=0.9, cycle_cost_cents_per_kwh=1.0, reserve_kwh=1.35
)


@dataclass(frozen=True)
class DqnSettings:
    """DQN hyperparameters; defaults are SB3 2.x's with the paper's learning rate.

    Typed and pure, so a profile carries its trainer's settings without importing the trainer.
    """

    learning_rate: float = 1e-4
    buffer_size: int = 1_000_000
    learning_starts: int = 100
    batch_size: int = 32
    gamma: float = 0.99
    train_freq: int = 4
    gradient_steps: int = 1
    target_update_interval: int = 10_000
    exploration_fraction: float = 0.1
    exploration_initial_eps: float = 1.0
    exploration_final_eps: float = 0.05
    max_grad_norm: float = 10.0
    net_arch: tuple[int, ...] = (64, 64)
    double_dqn: bool = False
    n_step: int = 1
    replay_every_level: bool = False
    """Learn from every (charge level, action) of the slots visited so far, not only the
    visited level: prices do not depend on the battery, so a visited slot's prices give the
    exact transition of every level (1-step targets only; simulator/training/fast_dqn.py)."""

    def __post_init__(self) -> None:
        if self.replay_every_level and self.n_step != 1:
            raise ValueError("replay_every_level learns 1-step targets: set n_step = 1")

    def as_dict(self) -> dict[str, Any]:
        """Manifest form."""
        values = asdict(self)
        values["net_arch"] = list(self.net_arch)
        return values


@dataclass(frozen=True)
class Profile:
    """Everything that defines an MDP variant."""

    name: str
    battery: BatterySpec
    observation: ObservationSpec
    training: DqnSettings = field(default_factory=DqnSettings)
    """The trainer's settings for this agent (the paper protocol's unless a profile says else)."""
    slot_observation: SlotObservationSpec | None = None
    """Set for agents that decide inside the hour; `observation` is then the hourly part
    they share with the hourly profiles (its plan-hint kind picks the network)."""
    cadence: Cadence = HOURLY
    """How long each decided step lasts (core/cadence.py): the hour, or a step of the hour's
    prints for agents with a `slot_observation`."""
    home: HomeRule | None = None
    """The owner's rules of a battery behind the meter (core/home.py); None: the paper's
    arbitrage battery, with nothing else behind the meter."""

    def __post_init__(self) -> None:
        slot_home = self.slot_observation is not None and self.slot_observation.home
        if slot_home != (self.home is not None):
            raise ValueError(
                f"profile {self.name}: a home observation needs the owner's rules, and only it"
            )
        if self.cadence.decides_inside_the_hour and self.slot_observation is None:
            raise ValueError(
                f"profile {self.name}: a step shorter than the hour needs a slot observation"
            )
        hourly_rows = not self.cadence.decides_inside_the_hour and self.slot_observation
        if hourly_rows and self.home is None:
            raise ValueError(
                f"profile {self.name}: an hourly step has a slot observation only behind the "
                "meter (the offline hourly home agent)"
            )

    @property
    def decides_on_prints(self) -> bool:
        """The agent reads the slot machinery's rows (a slot observation), at any step."""
        return self.slot_observation is not None

    @property
    def live(self) -> bool:
        """The daemon, the replay and the demo can serve it. False only for the hourly home
        agent (`da-home`): it decides whole hours on the slot machinery for `rtp-battery
        savings` on hourly prices, while the daemon's hourly loop reads the hourly rows and
        the live battery behind the meter decides 5-minute prints (`da5-home`)."""
        return self.slot_observation is None or self.cadence.decides_inside_the_hour

    def observation_dict(self) -> dict[str, object]:
        """The observation spec a bundle of this profile records (and the loader checks)."""
        spec = self.slot_observation or self.observation
        return spec.as_dict()

    @property
    def observation_length(self) -> int:
        """Length of the observation the policy network reads."""
        return (self.slot_observation or self.observation).length


HOME_TRAINING = DqnSettings(
    gamma=0.995, learning_rate=1e-5, exploration_initial_eps=0.05, exploration_final_eps=0.02
)
"""The 5-minute home agents' trainer: little exploration, slow learning (the hint survives)."""

PROFILES: dict[str, Profile] = {
    "paper": Profile("paper", PAPER_BATTERY, PAPER_OBSERVATION),
    "tod": Profile("tod", PAPER_BATTERY, TOD_OBSERVATION),
    "lossy": Profile("lossy", LOSSY_BATTERY, PAPER_OBSERVATION),
    "hist": Profile("hist", PAPER_BATTERY, HIST_OBSERVATION),
    "da": Profile("da", PAPER_BATTERY, DAY_AHEAD_OBSERVATION),
    "da-nohint": Profile("da-nohint", PAPER_BATTERY, DAY_AHEAD_NO_HINT_OBSERVATION),
    "da-lossy": Profile("da-lossy", LOSSY_BATTERY, DAY_AHEAD_OBSERVATION),
    "da5": Profile(
        "da5",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        DqnSettings(gamma=0.995),
        slot_observation=DA5_OBSERVATION,
        cadence=FIVE_MINUTES,
    ),
    "da5-fit": Profile(
        "da5-fit",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        DqnSettings(gamma=0.995),
        slot_observation=DA5_FIT_OBSERVATION,
        cadence=FIVE_MINUTES,
    ),
    "da5-sdp": Profile(
        "da5-sdp",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        DqnSettings(gamma=0.995, n_step=12),
        slot_observation=DA5_SDP_OBSERVATION,
        cadence=FIVE_MINUTES,
    ),
    "da5-model": Profile(
        "da5-model",
        PAPER_BATTERY,
        DAY_AHEAD_NO_HINT_OBSERVATION,
        DqnSettings(gamma=0.995, n_step=12),
        slot_observation=DA5_MODEL_OBSERVATION,
        cadence=FIVE_MINUTES,
    ),
    "da5-lossy": Profile(
        "da5-lossy",
        LOSSY_BATTERY,
        DAY_AHEAD_OBSERVATION,
        DqnSettings(gamma=0.995),
        slot_observation=DA5_OBSERVATION,
        cadence=FIVE_MINUTES,
    ),
    "da5-home": Profile(
        "da5-home",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        HOME_TRAINING,
        slot_observation=DA5_HOME_OBSERVATION,
        cadence=FIVE_MINUTES,
        home=HomeRule("none"),
    ),
    "da5-home-sdp": Profile(
        "da5-home-sdp",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        HOME_TRAINING,
        slot_observation=DA5_HOME_SDP_OBSERVATION,
        cadence=FIVE_MINUTES,
        home=HomeRule("none"),
    ),
    "da-home": Profile(
        "da-home",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        replace(HOME_TRAINING, gamma=DqnSettings.gamma),  # an hour's step: the paper's γ
        slot_observation=DA_HOME_OBSERVATION,
        cadence=HOURLY,
        home=HomeRule("none"),
    ),
    "da15-fit": Profile(
        "da15-fit",
        PAPER_BATTERY,
        DAY_AHEAD_OBSERVATION,
        DqnSettings(gamma=0.995),
        slot_observation=DA15_FIT_OBSERVATION,
        cadence=FIFTEEN_MINUTES,
    ),
}


RESERVE_GRID_KWH = 1 / 12
"""An owner's reserve is rounded up to this grid: the slot battery's exact unit (5 kW × 5 min
is 5/12 kWh), so the exact DP stays exact and finite at either cadence."""


def with_reserve(profile: Profile, reserve_percent: float) -> Profile:
    """The profile as operated with an owner's backup reserve (`battery.reserve_percent`).

    The battery then discharges down to the reserve and never below it — as a Powerwall's own
    backup reserve works — in every model of it: the live decision's plan hint, the
    simulated battery, the ledger's rewards, the offline rollouts, the baselines and the
    optimum (so the optimum's cost of the reserve is the optimum without it minus this one).
    The trained profile stays the one a bundle is checked against. 0 % changes nothing.
    """
    if reserve_percent < 0 or reserve_percent >= 100:
        raise ValueError(f"reserve_percent must be in [0, 100), got {reserve_percent}")
    spec = profile.battery
    if reserve_percent == 0:
        return profile
    units = math.ceil(spec.capacity_kwh * reserve_percent / 100 / RESERVE_GRID_KWH - 1e-9)
    reserve = max(
        spec.reserve_kwh, min(units * RESERVE_GRID_KWH, spec.capacity_kwh - RESERVE_GRID_KWH)
    )
    return replace(profile, battery=replace(spec, reserve_kwh=reserve))


def get_profile(name: str) -> Profile:
    """Profile by name, with the valid names in the error."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; choose one of {sorted(PROFILES)}") from None


def require_live(profile: Profile, what: str) -> None:
    """Refuse an offline-only profile (`Profile.live`) where `what` would run it on a clock."""
    if not profile.live:
        raise ValueError(
            f"profile {profile.name} decides whole hours offline, for `rtp-battery savings` on "
            f"hourly prices; {what} runs on ComEd's live or replayed prints: behind the meter "
            "use a 5-minute home bundle (models/da5-home, docs/HOME.md)"
        )
