"""`nowcast_fit`: the nowcast rule fitted to the decision, not to squared price error.

Two parts, both on the train hours only:

- the carry: the least-squares slope of the hour's real-time − day-ahead deviation `lead`
  hours on (`carry_slopes`, leads 1–6) — how much of a spike's excess persists;
- the last print's weight against the hour's day-ahead price and a scale on the carry
  (`fit_nowcast`): the grid point whose `nowcast_mpc` earns the most on the train hours.

`benchmarks/intra_hour.py` reports it; the `da5-fit` profile (the bundled default) holds its
result on ComEd's prints of Jun 1–20 2024, rounded (tests/simulator/test_nowcast_fit.py refits
the slopes).
"""

from __future__ import annotations

import numpy as np

from controller.core.battery import BatterySpec
from controller.core.intra_hour import IntraHourMarket, slot_rollout
from controller.core.nowcast import nowcast_mpc

__all__ = ["carry_slopes", "fit_nowcast"]

CARRY_LEADS = 6
WEIGHTS = (0.0, 0.25, 0.5, 0.75, 1.0)
CARRY_SCALES = (0.0, 0.5, 1.0, 1.5)


def carry_slopes(market: IntraHourMarket, hours: tuple[int, int]) -> tuple[float, ...]:
    """Least-squares slope of the real-time − day-ahead deviation `lead` hours on, on `hours`."""
    assert market.day_ahead is not None
    first, last = hours
    billed = market.billed_cents_per_kwh
    day_ahead = np.array(
        [market.day_ahead_at(h, 1)[0] for h in range(first, last + CARRY_LEADS)]  # type: ignore[index]
    )
    deviation = billed[first : last + CARRY_LEADS] - day_ahead
    slopes = []
    for lead in range(1, CARRY_LEADS + 1):
        x, y = deviation[: last - first], deviation[lead : lead + last - first]
        slopes.append(float(np.dot(x, y) / np.dot(x, x)))
    return tuple(slopes)


def fit_nowcast(
    market: IntraHourMarket, spec: BatterySpec, train: tuple[int, int]
) -> tuple[float, tuple[float, ...], list[dict[str, float]]]:
    """The last print's weight and carry scale with the best profit on the train hours."""
    slopes = carry_slopes(market, train)
    grid = []
    for weight in WEIGHTS:
        for scale in CARRY_SCALES:
            carry = tuple(scale * s for s in slopes) if scale else ()
            result = slot_rollout(market, spec, nowcast_mpc(spec, weight, carry), *train)
            grid.append({"weight": weight, "carry_scale": scale, "usd": result.profit_usd})
    best = max(grid, key=lambda g: g["usd"])
    carry = tuple(best["carry_scale"] * s for s in slopes) if best["carry_scale"] else ()
    return best["weight"], carry, grid
