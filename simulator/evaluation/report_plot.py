"""`rtp-battery report --plot`: the ledger at a glance (controller/app/report.py builds the data).

Four panels over the period — the billed hourly price, the action of every step, the battery's
charge at each decision, the cumulative profit — and a fifth with each Chicago day's profit
next to what perfect foresight would have earned from that day's first charge.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from itertools import accumulate
from pathlib import Path

import matplotlib

__all__ = ["report_plot"]

matplotlib.use("Agg")
import matplotlib.dates as mdates
import matplotlib.pyplot as plt
from matplotlib.axes import Axes

from controller.app.report import LedgerReport
from controller.core.actions import Action
from controller.core.timestamps import CHICAGO
from simulator.evaluation.plots import ACTION_COLOURS


def _local(utc: int) -> datetime:
    return datetime.fromtimestamp(utc, UTC).astimezone(CHICAGO)


def report_plot(report: LedgerReport, path: Path, title: str) -> Path:
    """Write the PNG; the report must hold at least one step."""
    if not report.steps:
        raise ValueError("the report has no ledger rows to plot")
    fig, axes = plt.subplots(
        5, 1, figsize=(13, 11), gridspec_kw={"height_ratios": [2, 0.6, 1.5, 1.5, 1.6]}
    )
    hours = sorted(report.prices_cents_per_kwh)
    if hours:
        edges = [_local(h) for h in hours] + [_local(hours[-1]) + timedelta(hours=1)]
        axes[0].stairs([report.prices_cents_per_kwh[h] for h in hours], edges, color="black")
    axes[0].set_ylabel("billed ¢/kWh")
    axes[0].set_title(title)
    for decision, _ in report.steps:
        action = decision.action
        if action is not Action.IDLE:
            start = _local(decision.hour_start_utc)
            end = start + timedelta(seconds=decision.slot_s)
            axes[1].axvspan(start, end, color=ACTION_COLOURS[action], lw=0)
    axes[1].set_yticks([])
    axes[1].set_ylabel("action")
    axes[1].set_title("green = charge, red = discharge, blank = idle", fontsize=9)
    times = [_local(d.hour_start_utc) for d, _ in report.steps]
    charges = [d.charge_kwh for d, _ in report.steps]
    axes[2].plot(times, charges, color="#1f77b4", lw=1, drawstyle="steps-post")
    axes[2].set_ylabel("charge kWh")
    profit = list(accumulate((r or 0.0) / 100 for _, r in report.steps))
    axes[3].plot(times, profit, color="#9467bd", lw=1.2)
    axes[3].set_ylabel("cumulative $")
    for ax in axes[:4]:
        ax.sharex(axes[0])
        ax.grid(alpha=0.3)
        locator = mdates.AutoDateLocator(tz=CHICAGO)  # type: ignore[no-untyped-call]
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator, tz=CHICAGO))  # type: ignore[no-untyped-call]
    _daily_bars(axes[4], report)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _daily_bars(ax: Axes, report: LedgerReport) -> None:
    """Each day's profit next to its perfect foresight (none for partial days)."""
    xs = range(len(report.days))
    ax.bar([x - 0.2 for x in xs], [d.profit_usd for d in report.days], 0.4, label="controller")
    ax.bar(
        [x + 0.2 for x in xs],
        [d.hindsight_usd or 0.0 for d in report.days],
        0.4,
        label="perfect foresight (whole days)",
        color="#ff7f0e",
    )
    ax.set_xticks(list(xs), [f"{d.day:%b %d}" for d in report.days])
    ax.set_ylabel("$ per day")
    months = "; ".join(
        f"{m.month}: {m.profit_usd:.2f} USD"
        + (
            f" (whole days: {m.judged_profit_usd:.2f} vs {m.hindsight_usd:.2f} perfect, "
            f"{m.judged_days} day(s))"
            if m.judged_days
            else ""
        )
        for m in report.months()
    )
    ax.set_title(f"profit per Chicago day — {months}", fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3, axis="y")
