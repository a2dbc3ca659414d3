"""PNG figures after the paper: training curves (Fig. 1), cross-test bars (Fig. 2), and one
day of prices, actions and charge (Fig. 3). Matplotlib with the Agg backend (no screen)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from datetime import UTC, date, datetime, timedelta
from pathlib import Path
from typing import Protocol

import matplotlib

from controller.core.timestamps import CHICAGO

__all__ = ["ACTION_COLOURS", "replay_plot", "write_all"]

matplotlib.use("Agg")
import matplotlib.dates as mdates
import matplotlib.pyplot as plt
import numpy as np

from controller.core.accounting import RolloutResult
from controller.core.actions import Action
from controller.core.prices import HourlyPriceSeries
from controller.model.bundle import CURVE_FILE, read_manifest
from simulator.evaluation.evaluate import Evaluation

ACTION_COLOURS = {Action.IDLE: "#bbbbbb", Action.CHARGE: "#2ca02c", Action.DISCHARGE: "#d62728"}


def training_curves(model_dirs: Sequence[Path], path: Path) -> Path | None:
    """Greedy-evaluation profit (% of perfect) against training steps, one line per agent."""
    if not model_dirs:
        return None
    fig, ax = plt.subplots(figsize=(9, 5))
    for bundle in model_dirs:
        manifest = read_manifest(bundle)
        with (bundle / CURVE_FILE).open(encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
        steps = [int(r["step"]) for r in rows]
        pct = [float(r["pct_of_optimum"]) for r in rows]
        best = manifest.evaluation["best_pct_of_optimum"]
        best_step = manifest.evaluation["best_step"]
        ax.plot(
            steps,
            pct,
            marker="o",
            markersize=3,
            label=f"{manifest.name} (best {best:.1f} % at step {best_step:,})",
        )
    ax.axhline(100, color="black", linestyle="--", linewidth=1, label="perfect foresight")
    ax.set_xlabel("training steps")
    ax.set_ylabel("greedy evaluation on the training series\n(% of perfect-foresight optimum)")
    ax.set_title("Training curves (paper Fig. 1)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def cross_test(report: Evaluation, path: Path) -> Path:
    """Left: models' normalised cross-test score; right: everyone's % of perfect."""
    names = [s.name for s in report.series]
    models = [e.name for e in report.series[0].entries if e.kind == "model"]
    policies = [e.name for e in report.series[0].entries]
    fig, axes = plt.subplots(
        1, 2 if models else 1, figsize=(14 if models else 8, 6.5), squeeze=False
    )
    x = np.arange(len(names))
    if models:
        ax = axes[0][0]
        width = 0.8 / len(models)
        for i, model in enumerate(models):
            scores = [
                next(
                    (
                        100 * e.normalised_score
                        for e in s.entries
                        if e.name == model and e.normalised_score is not None
                    ),
                    np.nan,
                )
                for s in report.series
            ]
            bars = ax.bar(
                x + (i - (len(models) - 1) / 2) * width, scores, width, label=f"agent {model}"
            )
            ax.bar_label(bars, fmt="%.0f", fontsize=6)
        ax.axhline(100, color="black", linewidth=1)
        ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel("agent A on B / agent B on B (%)\n(no bar: series has no own agent)")
        ax.set_title("Cross-test, normalised (paper Fig. 2)")
        ax.set_ylim(0, max(115.0, ax.get_ylim()[1]))
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=2)
        ax.grid(axis="y", alpha=0.3)
    ax = axes[0][-1]
    width = 0.8 / len(policies)
    for i, policy in enumerate(policies):
        pct = [next(e.pct_of_optimum for e in s.entries if e.name == policy) for s in report.series]
        ax.bar(x + (i - (len(policies) - 1) / 2) * width, pct, width, label=policy)
    ax.axhline(100, color="black", linestyle="--", linewidth=1)
    ax.set_xticks(x, names, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("% of perfect-foresight optimum")
    ax.set_title("Every policy on every series")
    ax.set_ylim(min(0.0, ax.get_ylim()[0]), 110)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.28), ncol=3)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def widest_day(series: HourlyPriceSeries, skip_hours: int = 48) -> date:
    """The local day (America/Chicago) with the largest max-min price range."""
    best, best_range = None, -1.0
    by_day: dict[date, list[float]] = {}
    for index in range(skip_hours, len(series)):
        local = datetime.fromtimestamp(series.hour_start_utc(index), tz=CHICAGO).date()
        by_day.setdefault(local, []).append(float(series.prices_cents_per_kwh[index]))
    for day, prices in by_day.items():
        if len(prices) >= 23 and max(prices) - min(prices) > best_range:
            best, best_range = day, max(prices) - min(prices)
    if best is None:
        raise ValueError(f"series {series.name} has no complete local day to plot")
    return best


def day_plot(
    series: HourlyPriceSeries, rollouts: dict[str, RolloutResult], day: date, path: Path
) -> Path:
    """Prices, each policy's actions and charge over one local day."""
    start = datetime.combine(day, datetime.min.time(), tzinfo=CHICAGO)
    end = start + timedelta(days=1)
    first = rollouts[next(iter(rollouts))].first_index
    hours = [
        i
        for i in range(first, len(series))
        if start.timestamp() <= series.hour_start_utc(i) < end.timestamp()
    ]
    if not hours:
        raise ValueError(f"{day} is not within the evaluated hours of {series.name}")
    times = [datetime.fromtimestamp(series.hour_start_utc(i), tz=CHICAGO) for i in hours]
    edges = [*times, times[-1] + timedelta(hours=1)]
    prices = series.prices_cents_per_kwh[hours]
    fig, axes = plt.subplots(
        3, 1, figsize=(10, 8), sharex=True, gridspec_kw={"height_ratios": [2, 1.2, 2]}
    )
    axes[0].stairs(prices, edges, color="black", linewidth=1.5, baseline=None)
    axes[0].set_ylabel("price (¢/kWh)")
    axes[0].set_title(f"{series.name}: {day.isoformat()} (America/Chicago)")
    axes[0].grid(alpha=0.3)
    for row, (name, result) in enumerate(rollouts.items()):
        actions = result.actions[[i - result.first_index for i in hours]]
        for t, action in zip(times, actions, strict=True):
            axes[1].barh(
                row,
                1 / 24,
                left=mdates.date2num(t),  # type: ignore[no-untyped-call]
                height=0.7,
                color=ACTION_COLOURS[Action(int(action))],
            )
        charges = [*result.charge_before_kwh[[i - result.first_index for i in hours]]]
        after = hours[-1] + 1 - result.first_index
        charges.append(
            result.charge_before_kwh[after]
            if after < len(result.actions)
            else result.final_charge_kwh
        )
        axes[2].plot(edges, charges, drawstyle="default", marker=".", label=name)
    axes[1].set_yticks(range(len(rollouts)), list(rollouts))
    axes[1].set_title("actions: green = charge, red = discharge, grey = idle", fontsize=9)
    axes[2].set_ylabel("charge at hour start (kWh)")
    axes[2].legend(fontsize=8)
    axes[2].grid(alpha=0.3)
    hour_labels = mdates.DateFormatter("%H:%M", tz=CHICAGO)  # type: ignore[no-untyped-call]
    axes[2].xaxis.set_major_formatter(hour_labels)
    axes[2].set_xlabel("local time")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_all(
    report: Evaluation, model_dirs: Sequence[Path], out_dir: Path, day: str | None = None
) -> list[Path]:
    """Write every figure into `out_dir`; returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [cross_test(report, out_dir / "cross_test.png")]
    curves = training_curves(model_dirs, out_dir / "training_curves.png")
    if curves:
        written.append(curves)
    first = report.series[0]
    series = report.loaded[first.name]
    chosen = date.fromisoformat(day) if day else widest_day(series)
    models = [e.name for e in first.entries if e.kind == "model"]
    own = next((e.name for e in first.entries if e.trained_on_this_series), None)
    shown = [own or (models[0] if models else "persistence_mpc"), "persistence_mpc"]
    optimum = report.optima[first.name]
    rollouts = {
        "perfect foresight": _optimum_as_rollout(optimum.actions, optimum.charge_levels_kwh, series)
    }
    for name in dict.fromkeys(shown):
        rollouts[name] = report.rollouts[(first.name, name)]
    written.append(day_plot(series, rollouts, chosen, out_dir / "day.png"))
    return written


def _optimum_as_rollout(
    actions: np.ndarray, charges: np.ndarray, series: HourlyPriceSeries
) -> RolloutResult:
    n = len(actions)
    zeros = np.zeros(n)
    first = len(series) - n
    return RolloutResult(
        first,
        actions,
        charges,
        zeros,
        zeros,
        zeros,
        float(charges[-1]),
        float(series.prices_cents_per_kwh[-1]),
        0.0,
    )


class ReplayedHour(Protocol):
    """What the replay plot reads of one replayed step, an hour or a 5-minute slot (the
    replay's ledger rows have it).

    A structural type, so evaluation does not import the world (docs/ARCHITECTURE.md).
    """

    @property
    def hour_start_utc(self) -> int:
        """UTC start of the step, epoch seconds."""
        ...

    @property
    def slot_s(self) -> int:
        """The step's length: 3600 (an hour) or 300 (a slot)."""
        ...

    @property
    def price_cents_per_kwh(self) -> float:
        """The hour's price."""
        ...

    @property
    def action(self) -> str:
        """Wire name of the applied action."""
        ...

    @property
    def reward_cents(self) -> float:
        """The hour's mark-to-market reward."""
        ...

    @property
    def missed(self) -> bool:
        """No command was applied."""
        ...

    @property
    def charge_before_kwh(self) -> float:
        """Charge at the start of the hour."""
        ...

    @property
    def charge_after_kwh(self) -> float:
        """Charge at its end."""
        ...


def replay_plot(
    series: HourlyPriceSeries, records: Sequence[ReplayedHour], path: Path, title: str
) -> Path:
    """Prices, the controller's actions and the battery's charge over a whole replay."""
    path.parent.mkdir(parents=True, exist_ok=True)
    times = [datetime.fromtimestamp(r.hour_start_utc, UTC).astimezone(CHICAGO) for r in records]
    step = timedelta(seconds=records[-1].slot_s)
    edges = [*times, times[-1] + step]
    unit = "slot" if step < timedelta(hours=1) else "hour"
    fig, axes = plt.subplots(
        3, 1, figsize=(13, 8), sharex=True, gridspec_kw={"height_ratios": [2.2, 0.6, 1.6]}
    )
    axes[0].stairs(
        [r.price_cents_per_kwh for r in records], edges, color="black", linewidth=0.8, baseline=None
    )
    axes[0].set_ylabel("price (¢/kWh)" if unit == "hour" else "billed hourly mean (¢/kWh)")
    profit = sum(r.reward_cents for r in records) / 100
    missed = sum(r.missed for r in records)
    axes[0].set_title(f"{title}: profit ${profit:.2f}, {missed} missed {unit}(s)")
    axes[0].grid(alpha=0.3)
    for t, record in zip(times, records, strict=True):
        action = Action.from_wire_name(record.action)
        if action is not Action.IDLE:
            axes[1].axvspan(t, t + step, color=ACTION_COLOURS[action], lw=0)
    axes[1].set_yticks([])
    axes[1].set_ylabel("action")
    axes[1].set_title("green = charge, red = discharge, blank = idle", fontsize=9)
    charges = [r.charge_before_kwh for r in records] + [records[-1].charge_after_kwh]
    axes[2].plot(edges, charges, color="#1f77b4", linewidth=1)
    axes[2].set_ylabel("charge (kWh)")
    top = max(13.5, *(r.charge_after_kwh for r in records))
    axes[2].set_ylim(-0.5, top + 0.5)
    axes[2].grid(alpha=0.3)
    day_labels = mdates.DateFormatter("%b %d", tz=CHICAGO)  # type: ignore[no-untyped-call]
    # one tick per local day (the default repeats a day's label)
    if edges[-1] - edges[0] <= timedelta(days=21):
        axes[2].xaxis.set_major_locator(mdates.DayLocator(tz=CHICAGO))  # type: ignore[no-untyped-call]
    axes[2].xaxis.set_major_formatter(day_labels)
    axes[2].set_xlabel("America/Chicago")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
