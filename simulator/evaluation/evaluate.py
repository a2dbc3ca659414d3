"""Evaluation: every model and baseline on every series, next to the perfect-foresight optimum.

For each series: the optimum (exact DP), each causal baseline and each model, in dollars and in
% of the optimum; for models also the paper's normalised cross-test score
`reward(A on B) / reward(B's own agent on B)`, where B's own agent is the model whose manifest
records B's sha256 as its training series.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from controller.core.accounting import RolloutResult
from controller.core.baselines import baseline_rollouts
from controller.core.intra_hour import SlotRolloutResult
from controller.core.market import Market, Period
from controller.core.optimum import OptimumResult, perfect_foresight
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import Profile
from controller.core.timestamps import format_iso_utc
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import load_price_file, price_file_sha256
from simulator.evaluation.markets import day_ahead_for
from simulator.training.policy_rollout import evaluate_policy

__all__ = [
    "Entry",
    "Evaluation",
    "LoadedModel",
    "SeriesReport",
    "evaluate",
    "format_markdown",
    "format_table",
    "load_models",
    "write_json",
]

MIN_EVALUATED_HOURS = 1
"""Decided hours a series must have after its observation history (a score needs one hour)."""


@dataclass
class Entry:
    """One policy on one series."""

    name: str
    kind: str  # "baseline" | "model"
    profit_usd: float
    pct_of_optimum: float
    normalised_score: float | None = None
    trained_on_this_series: bool = False


@dataclass
class SeriesReport:
    """All results on one series."""

    name: str
    path: str
    sha256: str
    start_utc: str
    end_utc: str
    hours: int
    optimum_usd: float
    entries: list[Entry] = field(default_factory=list)


@dataclass
class LoadedModel:
    """A bundle with what the cross-test needs."""

    name: str
    policy: Sb3DqnPolicy
    training_sha256: str
    bundle_dir: Path


@dataclass
class Evaluation:
    """The full report, plus the rollouts kept for plotting (not serialised)."""

    profile: str
    series: list[SeriesReport]
    rollouts: dict[tuple[str, str], RolloutResult] = field(default_factory=dict)
    slot_rollouts: dict[tuple[str, str], SlotRolloutResult] = field(default_factory=dict)
    """5-minute profiles (evaluate_slots.py): each model's slot-by-slot rollout."""
    optima: dict[str, OptimumResult] = field(default_factory=dict)
    loaded: dict[str, HourlyPriceSeries] = field(default_factory=dict)

    def mean_cross_score(self) -> float | None:
        """Mean normalised score of agents on series they were not trained on."""
        scores = [
            e.normalised_score
            for s in self.series
            for e in s.entries
            if e.kind == "model" and not e.trained_on_this_series and e.normalised_score is not None
        ]
        return sum(scores) / len(scores) if scores else None

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "profile": self.profile,
            "mean_cross_score": self.mean_cross_score(),
            "series": [asdict(s) for s in self.series],
        }


def _pct(value_usd: float, optimum_usd: float) -> float:
    return 100.0 * value_usd / optimum_usd if optimum_usd else 0.0


def load_models(model_dirs: Sequence[Path], profile: Profile) -> list[LoadedModel]:
    """Load and verify each bundle (ModelBundleError names the bad one)."""
    models = []
    for bundle in model_dirs:
        policy = Sb3DqnPolicy.load(bundle, profile)
        assert policy.manifest is not None
        models.append(
            LoadedModel(
                policy.manifest.name, policy, policy.manifest.training_series.sha256, bundle
            )
        )
    return models


def _day_ahead_for(
    series: HourlyPriceSeries, path: Path | None, first: int
) -> HourlyPriceSeries | None:
    """The day-ahead series for a traded series; it must cover every evaluated hour."""
    if path is None:
        return None
    day_ahead = day_ahead_for(series, path)
    if day_ahead.start_utc > series.hour_start_utc(first) or day_ahead.end_utc < series.end_utc:
        raise ValueError(
            f"day-ahead prices {path} ({format_iso_utc(day_ahead.start_utc)} … "
            f"{format_iso_utc(day_ahead.end_utc)}) do not cover the evaluated hours of "
            f"{series.name} ({format_iso_utc(series.hour_start_utc(first))} … "
            f"{format_iso_utc(series.end_utc)}); cut the series to the day-ahead range"
        )
    return day_ahead


def evaluate(
    series_paths: Sequence[Path],
    models: Sequence[LoadedModel],
    profile: Profile,
    day_ahead_paths: Sequence[Path | None] | None = None,
) -> Evaluation:
    """Evaluate everything on everything.

    `day_ahead_paths` (one per series; `same` = the series is its own day-ahead price) feeds
    the day-ahead MPC baseline and the profiles that observe day-ahead prices.
    """
    report = Evaluation(profile=profile.name, series=[])
    day_ahead_paths = day_ahead_paths or [None] * len(series_paths)
    if len(day_ahead_paths) != len(series_paths):
        raise ValueError("give one day-ahead file (or 'same') per price series")
    for path, day_ahead_path in zip(series_paths, day_ahead_paths, strict=True):
        report.series.append(_evaluate_series(report, path, day_ahead_path, models, profile))
    return report


def _evaluate_series(
    report: Evaluation,
    path: Path,
    day_ahead_path: Path | None,
    models: Sequence[LoadedModel],
    profile: Profile,
) -> SeriesReport:
    """One series: its optimum, every baseline and every model (rollouts kept in `report`)."""
    first = profile.observation.n_prices
    series = load_price_file(path)
    series.require_hours(
        first + MIN_EVALUATED_HOURS,
        f"evaluating profile {profile.name!r} ({first} hours of observation history, then "
        f"at least {MIN_EVALUATED_HOURS} decided hour)",
    )
    day_ahead = _day_ahead_for(series, day_ahead_path, first)
    if profile.observation.needs_day_ahead and day_ahead is None:
        raise ValueError(
            f"profile {profile.name!r} observes day-ahead prices: give --day-ahead for "
            f"{path} ('same' for a day-ahead-priced series)"
        )
    sha = price_file_sha256(path)
    optimum = perfect_foresight(series, profile.battery, first)
    entry_report = SeriesReport(
        series.name,
        str(path),
        sha,
        format_iso_utc(series.start_utc),
        format_iso_utc(series.end_utc),
        len(series),
        optimum.value_usd,
    )
    report.optima[series.name] = optimum
    report.loaded[series.name] = series
    for name, result in baseline_rollouts(profile.battery, series, day_ahead, first).items():
        report.rollouts[(series.name, name)] = result
        pct = _pct(result.profit_usd, optimum.value_usd)
        entry_report.entries.append(Entry(name, "baseline", result.profit_usd, pct))
    period = Period(Market(series, day_ahead, series.name), first, len(series))
    model_results = {m.name: evaluate_policy(m.policy, period, profile) for m in models}
    native = next((m for m in models if m.training_sha256 == sha), None)
    native_usd = model_results[native.name].profit_usd if native else None
    for model in models:
        result = model_results[model.name]
        report.rollouts[(series.name, model.name)] = result
        score = result.profit_usd / native_usd if native_usd else None
        pct = _pct(result.profit_usd, optimum.value_usd)
        entry_report.entries.append(
            Entry(model.name, "model", result.profit_usd, pct, score, model is native)
        )
    return entry_report


def _rows(report: Evaluation) -> list[list[str]]:
    rows = []
    for s in report.series:
        rows.append([s.name, "optimum (perfect foresight)", f"{s.optimum_usd:.2f}", "100.0", ""])
        for e in s.entries:
            label = f"{e.name}{' (own series)' if e.trained_on_this_series else ''}"
            score = "" if e.normalised_score is None else f"{100 * e.normalised_score:.1f}"
            rows.append(
                [
                    s.name,
                    f"{e.kind}: {label}",
                    f"{e.profit_usd:.2f}",
                    f"{e.pct_of_optimum:.1f}",
                    score,
                ]
            )
    return rows


HEADER = ["series", "policy", "profit $", "% of perfect", "normalised %"]


def format_table(report: Evaluation) -> str:
    """Aligned plain-text table for the terminal."""
    rows = [HEADER, *_rows(report)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    lines = []
    for index, row in enumerate(rows):
        cells = [
            c.ljust(w) if i < 2 else c.rjust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        lines.append("  ".join(cells).rstrip())
        if index == 0:
            lines.append("  ".join("-" * w for w in widths))
    cross = report.mean_cross_score()
    if cross is not None:
        lines.append(f"mean cross-test normalised score: {100 * cross:.1f} %")
    return "\n".join(lines)


def format_markdown(report: Evaluation) -> str:
    """GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(row) + " |" for row in _rows(report)]
    cross = report.mean_cross_score()
    if cross is not None:
        lines.append(f"\nMean cross-test normalised score: {100 * cross:.1f} %")
    return "\n".join(lines) + "\n"


def write_json(report: Evaluation, path: Path) -> None:
    """Write the JSON report."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report.to_json(), indent=2) + "\n", encoding="utf-8")
