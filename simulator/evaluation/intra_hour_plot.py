"""One day inside the hour, as a PNG: the 5-minute prints against what is billed and what the
day-ahead market said, and what two policies did with them, step by step (each rollout at its
own cadence: 5 or 15 minutes, or held for the hour).

Top: prints (steps), each hour's billed mean, the hour's day-ahead price. Middle: the actions
of two slot policies (e.g. the hourly day-ahead planner and `nowcast_mpc`), one row each.
Bottom: their charge. Matplotlib with the Agg backend (no screen).
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import matplotlib

__all__ = ["day_plot", "spikiest_day"]

matplotlib.use("Agg")
import matplotlib.dates as mdates
import matplotlib.pyplot as plt
import numpy as np

from controller.core.cadence import PRINTS_PER_HOUR
from controller.core.intra_hour import IntraHourMarket, SlotRolloutResult
from controller.core.timestamps import CHICAGO, HOUR_S
from simulator.evaluation.plots import ACTION_COLOURS


def _times(
    market: IntraHourMarket, first_hour: int, n_hours: int, per_hour: int = PRINTS_PER_HOUR
) -> list[datetime]:
    """The edges of the day's steps, `per_hour` to the hour (default: the prints)."""
    start, step_s = market.hour_start_utc(first_hour), HOUR_S // per_hour
    return [datetime.fromtimestamp(start + k * step_s, UTC) for k in range(n_hours * per_hour + 1)]


def spikiest_day(market: IntraHourMarket, first_hour: int, last_hour: int) -> int:
    """First hour of the 24-hour block (on Chicago midnights) with the highest print."""
    starts = [
        h
        for h in range(first_hour, last_hour - 23)
        if datetime.fromtimestamp(market.hour_start_utc(h), UTC).astimezone(CHICAGO).hour == 0
    ]
    peaks = [np.nanmax(market.prints_cents_per_kwh[h : h + 24]) for h in starts]
    return starts[int(np.argmax(peaks))]


def day_plot(
    market: IntraHourMarket,
    rollouts: dict[str, SlotRolloutResult],
    first_hour: int,
    path: Path,
    n_hours: int = 24,
) -> Path:
    """Prints, billed means, day-ahead prices, and each rollout's actions and charge."""
    times = _times(market, first_hour, n_hours)
    hours = range(first_hour, first_hour + n_hours)
    fig, (top, middle, bottom) = plt.subplots(
        3, 1, figsize=(12, 8), sharex=True, gridspec_kw={"height_ratios": [3, 1, 2]}
    )
    prints = market.prints_cents_per_kwh[first_hour : first_hour + n_hours].ravel()
    top.step(times[1:], prints, where="pre", lw=0.9, color="#1f77b4", label="5-minute print")
    billed = np.repeat(
        market.billed_cents_per_kwh[first_hour : first_hour + n_hours], PRINTS_PER_HOUR
    )
    top.step(times[1:], billed, where="pre", lw=2, color="#000000", label="billed hourly mean")
    if market.day_ahead is not None:
        day_ahead = [market.day_ahead_at(h, 1)[0] for h in hours]  # type: ignore[index]
        top.step(
            times[1:],
            np.repeat(day_ahead, PRINTS_PER_HOUR),
            where="pre",
            lw=1.2,
            ls="--",
            color="#ff7f0e",
            label="day-ahead price",
        )
    top.set_ylabel("¢/kWh")
    top.legend(loc="upper left", fontsize=8)
    for row, (name, result) in enumerate(rollouts.items()):
        offset = first_hour - result.first_hour
        per_hour = result.actions.shape[1]
        steps = _times(market, first_hour, n_hours, per_hour)
        edges = mdates.date2num(steps)  # type: ignore[no-untyped-call]
        actions = result.actions[offset : offset + n_hours].ravel()
        width = HOUR_S / per_hour / 86400
        for action, colour in ACTION_COLOURS.items():
            spans = [(edges[k], width) for k in np.flatnonzero(actions == action)]
            middle.broken_barh(spans, (row - 0.4, 0.8), color=colour)
        charge = result.charge_before_kwh[offset : offset + n_hours].ravel()
        bottom.step(steps[:-1], charge, where="post", label=name)
    middle.set_yticks(range(len(rollouts)), list(rollouts))
    middle.set_title("actions per step (green charge, red discharge, grey idle)", fontsize=9)
    bottom.set_ylabel("charge kWh")
    bottom.legend(loc="upper left", fontsize=8)
    bottom.xaxis.set_major_formatter(mdates.DateFormatter("%H:%M", tz=CHICAGO))  # type: ignore[no-untyped-call]
    local_day = times[0].astimezone(CHICAGO).strftime("%Y-%m-%d")
    top.set_title(f"{market.name}: {local_day} (America/Chicago)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
