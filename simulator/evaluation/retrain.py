"""`rtp-battery retrain`: train a candidate on recent ComEd prices, promote it only if it is not
worse than the running bundle on the latest days it never saw, reload the daemon.

1. Fetch `retrain.history_days` of ComEd prints ending yesterday (Chicago), and the day-ahead
   prices for profiles that observe them, into `<state_dir>/retrain/prices` (the monthly cache
   `prices fetch` keeps, so a monthly run fetches one new month). A run of up to
   `retrain.fill_gap_hours` hours without any print is interpolated (core
   `fill_empty_hours`) and listed in the summary; a longer one stops the retrain.
2. Split them in time: the candidate trains on the days before the last
   `validation_days + evaluation_days`, chooses its checkpoint on the next `validation_days`,
   and both bundles are scored on the last `evaluation_days` — which the candidate's training
   file does not even contain.
3. Train the candidate with the running bundle's profile (its defaults, `retrain.steps`,
   `retrain.seed`; a deviation model refitted on every day before the evaluation days once
   the checkpoint is chosen) into a new directory of its own under `bundles/` beside
   `policy.model_dir` (`.candidate-…` until promoted; stores/bundles.py).
4. Score both on the evaluation days with the battery the daemon runs (with the owner's
   reserve), the same offline evaluation `rtp-battery evaluate` prints.
5. Promote when candidate >= running - `retrain.margin_usd` (stores/bundles.py: one atomic
   symlink switch, the old bundle kept for `--rollback`), then run `retrain.reload_command`
   (`systemctl reload`, the daemon's SIGHUP reload, which verifies the new bundle first and
   keeps the old one if it fails). A refused candidate's directory is deleted.

The whole run holds the bundle slot's lock (stores/bundles.py): a second retrain or a
rollback meanwhile exits 2 at once naming the holder, and the holder first deletes the
`.candidate-…` directories that killed retrains left.

Everything is logged; the summary is returned, printed as JSON and kept in
`<state_dir>/retrain/last.json`.
"""

from __future__ import annotations

import json
import logging
import shutil
import subprocess
from dataclasses import asdict, dataclass, field
from datetime import datetime, timedelta
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np

from controller.adapters.comed.archive import hourly_series
from controller.app.ports import PriceArchive
from controller.core.day_ahead import local_day_bounds_utc
from controller.core.errors import PriceGapError
from controller.core.prices import HourlyPriceSeries
from controller.core.print_series import PrintSeries, fill_empty_hours
from controller.core.profiles import Profile, get_profile, require_live, with_reserve
from controller.core.timestamps import CHICAGO, FIVE_MINUTES_S, HOUR_S, format_iso_utc
from controller.errors import PriceFeedEmpty
from controller.model.bundle import read_manifest
from controller.price_files import (
    load_print_file,
    save_price_file,
    save_print_file,
)
from controller.settings import ControllerSettings
from controller.stores.bundles import BundleSlot
from simulator.evaluation.evaluate import Evaluation, evaluate, load_models
from simulator.evaluation.evaluate_slots import HISTORY_HOURS as SLOT_HISTORY_HOURS
from simulator.evaluation.evaluate_slots import evaluate_slots
from simulator.training.agents import run_from_files, train_agent
from simulator.training.slot_agents import slot_run_from_files, train_slot_agent

__all__ = ["retrain", "rollback", "should_promote"]

log = logging.getLogger(__name__)


def _history_hours(profile: Profile) -> int:
    """Hours before the evaluation days that only fill the first observation: what the
    evaluation skips, so scoring starts exactly at the first evaluation day."""
    return (
        SLOT_HISTORY_HOURS
        if profile.cadence.decides_inside_the_hour
        else profile.observation.n_prices
    )


@dataclass
class RetrainSummary:
    """What a retrain (or a rollback) did, as JSON."""

    action: str
    """`promoted`, `refused`, or `rolled_back`."""
    running_bundle: str
    candidate_bundle: str | None = None
    profile: str = ""
    now_utc: str = ""
    periods: dict[str, str] = field(default_factory=dict)
    running_usd: float | None = None
    candidate_usd: float | None = None
    perfect_foresight_usd: float | None = None
    margin_usd: float = 0.0
    reload: str = "not run"
    filled_hours: list[str] = field(default_factory=list)
    """Hours without any ComEd print, interpolated for training and scoring."""
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> str:
        """Indented JSON."""
        return json.dumps(asdict(self), indent=2)


@dataclass(frozen=True)
class _Files:
    """The fetched prices, cut for training and for the evaluation."""

    train: Path
    evaluation: Path
    day_ahead: Path | None
    periods: dict[str, str]
    filled_hours: list[str]


def _fetch(
    settings: ControllerSettings,
    profile: Profile,
    now_utc: float,
    archive: PriceArchive,
    progress: bool,
) -> _Files:
    """Steps 1–2: fetch into the state dir's cache and write the cut files."""
    r = settings.retrain
    work = settings.state_dir / "retrain" / "prices"
    yesterday = datetime.fromtimestamp(now_utc, CHICAGO).date() - timedelta(days=1)
    first = yesterday - timedelta(days=r.history_days - 1)
    days, cache = (first.isoformat(), yesterday.isoformat(), work), work / "cache"
    five_minute_path = archive.prints_to_csv(
        *days, cache_dir=cache, progress=progress, now_utc=now_utc
    ).five_minute_path
    if five_minute_path is None:
        raise PriceFeedEmpty(
            f"ComEd returned no prints for {first} … {yesterday}: nothing to train on"
        )
    day_ahead = None
    if profile.observation.needs_day_ahead or profile.cadence.decides_inside_the_hour:
        try:
            day_ahead = archive.day_ahead_to_csv(
                *days, cache_dir=cache, progress=progress, now_utc=now_utc
            )
        except PriceFeedEmpty as error:
            raise PriceFeedEmpty(
                f"{error}; ComEd has no day-ahead prices that far back: shorten "
                "retrain.history_days"
            ) from error
    train_start = local_day_bounds_utc(first)[0]
    evaluation_start = local_day_bounds_utc(yesterday - timedelta(days=r.evaluation_days - 1))[0]
    validate_from = evaluation_start - r.validation_days * 24 * HOUR_S
    end = local_day_bounds_utc(yesterday)[1]
    periods = {
        "train_from": format_iso_utc(train_start),
        "validate_from": format_iso_utc(validate_from),
        "evaluate_from": format_iso_utc(evaluation_start),
        "evaluate_until": format_iso_utc(end),
    }
    history = evaluation_start - _history_hours(profile) * HOUR_S
    fetched = load_print_file(five_minute_path)
    prints, filled = _fill_by_period(
        fetched, (train_start, validate_from, evaluation_start, end), r.fill_gap_hours
    )
    series = hourly_series(prints.points(), train_start, end, "end")  # as `prices fetch` does
    _refuse_gaps(series, r.fill_gap_hours)
    if filled:
        log.warning("retrain: %d hour(s) without any ComEd print interpolated", len(filled))
    if profile.cadence.decides_inside_the_hour:
        train, evaluation = work / "train_5min.csv", work / "evaluation_5min.csv"
        save_print_file(train, prints.hours_between(train_start, evaluation_start))
        save_print_file(evaluation, prints.hours_between(history, end))
    else:
        train, evaluation = work / "train_hourly.csv", work / "evaluation_hourly.csv"
        save_price_file(train, series.slice_utc(None, evaluation_start), 6)
        save_price_file(evaluation, series.slice_utc(history, end), 6)
    return _Files(train, evaluation, day_ahead, periods, [format_iso_utc(h) for h in filled])


def _fill_by_period(
    prints: PrintSeries, bounds: tuple[int, ...], max_hours: int
) -> tuple[PrintSeries, list[int]]:
    """`fill_empty_hours` within each period between consecutive `bounds` (training,
    validation, evaluation) on its own, so no filled hour leans on a later period's prints:
    a gap across a boundary stays a gap, refused with the rest."""
    parts = [fill_empty_hours(prints.hours_between(a, b), max_hours) for a, b in pairwise(bounds)]
    values = np.concatenate([part.prices_cents_per_kwh for part, _ in parts])
    joined = PrintSeries(bounds[0] + FIVE_MINUTES_S, values, prints.name, prints.source)
    return joined, [hour for _, hours in parts for hour in hours]


def _refuse_gaps(series: HourlyPriceSeries, fill_gap_hours: int) -> None:
    """A gap the fill left (longer than allowed, or at either end of the window) stops the
    retrain here with advice that fits it, before any training."""
    runs = series.gaps()
    if not runs:
        return
    shown = ", ".join(f"{format_iso_utc(start)} ({n} h)" for start, n in runs[:3])
    raise PriceGapError(
        f"the fetched ComEd prices have {len(runs)} gap(s) without any print that "
        f"retrain.fill_gap_hours = {fill_gap_hours} does not fill (longer, or at the edge of "
        f"the training, validation or evaluation days): {shown}; nothing was trained or "
        "promoted. The retrain works again once the gap is older than retrain.history_days, "
        "or raise fill_gap_hours"
    )


def _train(
    settings: ControllerSettings,
    profile: Profile,
    files: _Files,
    out: Path,
    name: str,
    progress: bool,
) -> None:
    """Step 3: the candidate, checkpoint chosen on the validation days; `name` goes into its
    manifest (the directory's final name, not the `.candidate-` one it trains in)."""
    r = settings.retrain
    validation = (files.periods["validate_from"], files.periods["evaluate_from"])
    options: dict[str, Any] = {
        "seed": r.seed,
        "steps": r.steps,
        "eval_every": max(1, min(10_000, r.steps // 10)),
        "learning_rate": profile.training.learning_rate,
    }
    if profile.cadence.decides_inside_the_hour:
        slot_run = slot_run_from_files(
            profile.name, files.train, files.day_ahead, validation, **options
        )
        train_slot_agent(slot_run, out, progress=progress, name=name, refit_through_validation=True)
    else:
        run = run_from_files(profile.name, files.train, files.day_ahead, validation, **options)
        train_agent(run, out, progress=progress, name=name)


def _score(
    settings: ControllerSettings, profile: Profile, files: _Files, bundles: list[Path]
) -> tuple[list[float], float]:
    """Step 4: each bundle's profit on the evaluation days, and perfect foresight's."""
    operated = with_reserve(profile, settings.battery.reserve_percent)
    models = load_models(bundles, profile)
    for model, bundle in zip(models, bundles, strict=True):
        model.name = bundle.name  # two bundles may share a manifest name
    day_ahead = None if files.day_ahead is None else [files.day_ahead]
    report: Evaluation
    if profile.cadence.decides_inside_the_hour:
        assert day_ahead is not None
        report = evaluate_slots([files.evaluation], models, operated, day_ahead)
    else:
        report = evaluate([files.evaluation], models, operated, day_ahead)
    (series,) = report.series
    by_name = {e.name: e.profit_usd for e in series.entries if e.kind == "model"}
    return [by_name[m.name] for m in models], series.optimum_usd


def should_promote(candidate_usd: float, running_usd: float, margin_usd: float) -> bool:
    """The candidate is not worse than the running bundle, allowing `margin_usd` (negative:
    it must be better by that much)."""
    return candidate_usd >= running_usd - margin_usd


def reload_daemon(settings: ControllerSettings) -> str:
    """Run `retrain.reload_command`; what happened, for the summary."""
    command = settings.retrain.reload_command
    if not command:
        return "not configured (retrain.reload_command = [])"
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    except (OSError, subprocess.TimeoutExpired) as error:
        log.error("reload command %s failed: %s", command, error)
        return f"failed: {error}"
    if done.returncode != 0:
        log.error(
            "reload command %s exited %d: %s; the bundle is switched, so reload the daemon "
            "yourself (systemctl reload rtp-battery-controller, or SIGHUP to its pid) or set "
            "retrain.reload_command",
            command,
            done.returncode,
            done.stderr.strip(),
        )
        return f"failed: exit {done.returncode}: {done.stderr.strip()}"
    log.info("reload command %s done", command)
    return "ok"


def retrain(
    settings: ControllerSettings, now_utc: float, archive: PriceArchive, progress: bool = True
) -> RetrainSummary:
    """Steps 1–5 (see the module docstring) on the prices of `archive` (the registry's, for
    the configured source), holding the bundle slot's lock throughout: a second retrain (or a
    rollback) meanwhile fails at once with `BundleSlotBusyError`."""
    slot = BundleSlot(settings.policy.model_dir)
    slot.check()
    with slot.lock():
        return _retrain_locked(settings, slot, now_utc, archive, progress)


def _retrain_locked(
    settings: ControllerSettings,
    slot: BundleSlot,
    now_utc: float,
    archive: PriceArchive,
    progress: bool,
) -> RetrainSummary:
    running = slot.current()
    profile = get_profile(read_manifest(running).profile)
    require_live(profile, "retrain (it promotes a bundle the daemon serves)")
    stamp = datetime.fromtimestamp(now_utc, CHICAGO).strftime("%Y%m%d-%H%M")
    summary = RetrainSummary(
        "refused",
        str(running),
        profile=profile.name,
        now_utc=format_iso_utc(int(now_utc)),
        margin_usd=settings.retrain.margin_usd,
    )
    for leftover in slot.remove_leftovers():
        summary.notes.append(f"removed {leftover}, left by a retrain that did not finish")
    log.info("retrain: running bundle %s (profile %s)", running, profile.name)
    files = _fetch(settings, profile, now_utc, archive, progress)
    summary.periods = files.periods
    summary.filled_hours = files.filled_hours
    candidate = slot.new_candidate_dir(f"{profile.name}-{stamp}")
    summary.candidate_bundle = str(candidate)
    try:
        scores = _train_and_score(settings, profile, files, running, candidate, progress)
    except BaseException:
        shutil.rmtree(candidate, ignore_errors=True)  # a kill leaves it to the next retrain
        raise
    (running_usd, candidate_usd), optimum_usd = scores
    summary.running_usd, summary.candidate_usd = round(running_usd, 4), round(candidate_usd, 4)
    summary.perfect_foresight_usd = round(optimum_usd, 4)
    log.info(
        "retrain: evaluation days %s … %s: running $%.2f, candidate $%.2f, perfect foresight $%.2f",
        files.periods["evaluate_from"],
        files.periods["evaluate_until"],
        running_usd,
        candidate_usd,
        optimum_usd,
    )
    if should_promote(candidate_usd, running_usd, settings.retrain.margin_usd):
        promoted = slot.promote(candidate)
        summary.action, summary.candidate_bundle = "promoted", str(promoted)
        log.info("retrain: promoted %s (previous %s kept for --rollback)", promoted, running)
        summary.reload = reload_daemon(settings)
    else:
        shutil.rmtree(candidate)
        summary.notes.append("the refused candidate's directory was deleted")
        log.warning(
            "retrain: candidate refused: $%.2f < running $%.2f - margin $%.2f",
            candidate_usd,
            running_usd,
            settings.retrain.margin_usd,
        )
    _keep(settings, summary)
    return summary


def _train_and_score(
    settings: ControllerSettings,
    profile: Profile,
    files: _Files,
    running: Path,
    candidate: Path,
    progress: bool,
) -> tuple[list[float], float]:
    """Steps 3–4: the candidate trained under the name it will be promoted with, then both
    bundles scored."""
    log.info("retrain: training candidate %s", candidate)
    _train(settings, profile, files, candidate, BundleSlot.final_name(candidate), progress)
    return _score(settings, profile, files, [running, candidate])


def rollback(settings: ControllerSettings, now_utc: float) -> RetrainSummary:
    """`retrain --rollback`: serve the previous bundle again, then reload (holding the bundle
    slot's lock, so never in the middle of a retrain's promotion)."""
    slot = BundleSlot(settings.policy.model_dir)
    slot.check()
    with slot.lock():
        was = slot.current()
        now_serving = slot.rollback()
    summary = RetrainSummary(
        "rolled_back",
        str(now_serving),
        candidate_bundle=str(was),
        now_utc=format_iso_utc(int(now_utc)),
        profile=read_manifest(now_serving).profile,
        margin_usd=settings.retrain.margin_usd,
    )
    summary.notes.append(f"{was} is now the previous bundle (a second --rollback returns to it)")
    log.info("retrain --rollback: serving %s again (was %s)", now_serving, was)
    summary.reload = reload_daemon(settings)
    _keep(settings, summary)
    return summary


def _keep(settings: ControllerSettings, summary: RetrainSummary) -> None:
    where = settings.state_dir / "retrain" / "last.json"
    where.parent.mkdir(parents=True, exist_ok=True)
    where.write_text(summary.to_json() + "\n")
