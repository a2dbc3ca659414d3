"""The cadence: how long one step of the battery's command lasts, as data.

ComEd publishes a print every 5 minutes and bills each hour at the mean of its twelve prints.
A profile decides in steps of a whole number of prints that divides the hour: the paper's
hourly step (12 prints), the 5-minute slot (1 print), or anything between — a 15-minute step
(3 prints) for a battery whose vendor API is rate-limited. Everything that depends on the step
reads it from here: the slot battery's energy per step (core/slots.py), the rollouts, the
optimum and the observation's print positions (core/intra_hour.py, core/slot_observation.py),
the loop's step boundaries (controller/app/control_loop.py) and the replay's clock.

A step is addressed by the *print position* at its start: how many of the hour's prints lie
before it (0, 3, 6, 9 for 15 minutes). So what a step knows — the prints published by its
decision — is one rule for every cadence, and a 5-minute slot's position is its index.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.core.prints import PRINTS_PER_HOUR
from controller.core.timestamps import FIVE_MINUTES_S, HOUR_S

PRINT_S = FIVE_MINUTES_S
"""The length of one ComEd print's interval."""

__all__ = [
    "FIFTEEN_MINUTES",
    "FIVE_MINUTES",
    "HOURLY",
    "PRINTS_PER_HOUR",
    "PRINT_S",
    "Cadence",
    "parse_cadence",
]


@dataclass(frozen=True)
class Cadence:
    """A step of `step_s` seconds: a whole number of prints that divides the hour."""

    step_s: int

    def __post_init__(self) -> None:
        if self.step_s <= 0 or self.step_s % PRINT_S or HOUR_S % self.step_s:
            raise ValueError(
                f"a step of {self.step_s} s is not a whole number of 5-minute prints dividing "
                "the hour; choose 5, 10, 15, 20 or 30 minutes, or an hour"
            )

    @property
    def name(self) -> str:
        """`hour`, or `<minutes>min` (`5min`, `15min`): the word configs and manifests use."""
        return "hour" if self.step_s == HOUR_S else f"{self.step_s // 60}min"

    @property
    def prints_per_step(self) -> int:
        """ComEd prints inside one step (12 for the hour)."""
        return self.step_s // PRINT_S

    @property
    def steps_per_hour(self) -> int:
        """Steps inside one billed hour (1 for the hour)."""
        return HOUR_S // self.step_s

    @property
    def decides_inside_the_hour(self) -> bool:
        """True for steps shorter than the hour: they decide on the hour's prints as they
        arrive (the slot machinery), not on complete hourly means."""
        return self.step_s < HOUR_S

    def step_start_utc(self, moment_utc: float) -> int:
        """Start of the step containing this instant."""
        moment = int(moment_utc)
        return moment - moment % self.step_s

    def print_position(self, step_start_utc: int) -> int:
        """The step's address inside its hour: the prints of the hour before its start."""
        return (step_start_utc % HOUR_S) // PRINT_S

    def print_positions(self) -> range:
        """The positions of the hour's steps, in order (0, 3, 6, 9 for 15 minutes)."""
        return range(0, PRINTS_PER_HOUR, self.prints_per_step)

    def __str__(self) -> str:
        return self.name


HOURLY = Cadence(HOUR_S)
FIVE_MINUTES = Cadence(PRINT_S)
FIFTEEN_MINUTES = Cadence(3 * PRINT_S)


def parse_cadence(name: str) -> Cadence:
    """`hour` or `<minutes>min` back to a cadence, with what is valid in the error."""
    if name == "hour":
        return HOURLY
    minutes = name.removesuffix("min")
    if minutes == name or not minutes.isdigit():
        raise ValueError(f"unknown cadence {name!r}; write hour, 5min, 15min …")
    return Cadence(int(minutes) * 60)
