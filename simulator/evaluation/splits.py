"""The out-of-sample splits every agent benchmark uses (time-ordered and cross-series).

- real-time group: train on PJM-RTO real-time 2016 Jan–Aug, choose the checkpoint on Sep–Oct,
  score on Nov–Dec 2016 and on ComEd's own real-time prices Jun–Jul 2024 (with PJM's COMED
  day-ahead prices as the day-ahead feature);
- day-ahead group: train on PJM-RTO day-ahead 2016 Jan–Aug, choose on Sep–Oct, score on
  Nov–Dec 2016, PJM-RTO 2017, ComEd 2019 and COMED Jun–Sep 2025.

Splits are UTC instants at Chicago midnights; test hours are never trained or selected on.
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.core.market import Period
from simulator.evaluation import markets

__all__ = ["GROUPS", "Group", "group_periods"]

SPLIT_TRAIN_END = "2016-09-01T05:00"
SPLIT_VALIDATION_END = "2016-11-01T05:00"


@dataclass(frozen=True)
class Group:
    """One training market and the test periods its agents are scored on."""

    name: str
    market: str
    tests: tuple[tuple[str, str | None, str | None], ...]  # (market, start, end)


GROUPS = (
    Group(
        "real-time",
        "pjm_rt_2016",
        (("pjm_rt_2016", SPLIT_VALIDATION_END, None), ("comed_rt_2024", None, None)),
    ),
    Group(
        "day-ahead",
        "pjm_da_2016",
        (
            ("pjm_da_2016", SPLIT_VALIDATION_END, None),
            ("pjm_da_2017", None, None),
            ("comed_da_2019", None, None),
            ("comed_da_2025", None, None),
        ),
    ),
)


def group_periods(group: Group) -> tuple[Period, Period, list[Period]]:
    """Training, validation and test periods of a group."""
    market = markets.load_market(group.market)
    train = markets.period(market, None, SPLIT_TRAIN_END)
    validation = markets.period(market, SPLIT_TRAIN_END, SPLIT_VALIDATION_END)
    tests = [markets.period(markets.load_market(m), a, b) for m, a, b in group.tests]
    return train, validation, tests
