"""`rtp-battery evaluate` for profiles that decide inside the hour: step-by-step rollouts on
5-minute files, at the profile's cadence (5 or 15 minutes, core/cadence.py).

Per file: hourly perfect foresight on the step battery (the bound), the hourly day-ahead planner
held for each hour, `nowcast_mpc` with both named estimates, `sdp_mpc` on the deviation model of
each bundle that carries one, and each model — all through
`intra_hour.slot_rollout` with the default timing model (core/slots.py), the numbers the live
daemon's loop at that cadence is built to reproduce. Reuses `evaluate.Evaluation` so the
table, JSON and Markdown look like the hourly report.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from controller.core.cadence import FIVE_MINUTES
from controller.core.intra_hour import IntraHourMarket, slot_perfect_foresight, slot_rollout
from controller.core.nowcast import ESTIMATES, hourly_day_ahead_mpc, nowcast_mpc
from controller.core.profiles import Profile
from controller.core.sdp import sdp_mpc
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.timestamps import format_iso_utc
from controller.price_files import load_day_ahead_file, load_print_file, price_file_sha256
from simulator.evaluation.evaluate import Entry, Evaluation, LoadedModel, SeriesReport, _pct
from simulator.training.slot_table import slot_policy_decide

__all__ = ["HISTORY_HOURS", "evaluate_slots"]

HISTORY_HOURS = 48


def evaluate_slots(
    prints_paths: Sequence[Path],
    models: Sequence[LoadedModel],
    profile: Profile,
    day_ahead_paths: Sequence[Path] | None,
) -> Evaluation:
    """Every policy on every 5-minute file (each needs its day-ahead file)."""
    if profile.slot_observation is None:
        raise ValueError(f"profile {profile.name} decides hours; use the hourly evaluation")
    if not day_ahead_paths or len(day_ahead_paths) != len(prints_paths):
        raise ValueError(
            f"profile {profile.name} plans on day-ahead prices: give one --day-ahead file per "
            "--prices file"
        )
    report = Evaluation(profile.name, [])
    for path, day_ahead_path in zip(prints_paths, day_ahead_paths, strict=True):
        prints, day_ahead = load_print_file(path), load_day_ahead_file(day_ahead_path)
        market = IntraHourMarket.over_day_ahead(prints, day_ahead)
        report.series.append(_evaluate_market(market, path, models, profile, report))
    return report


def _evaluate_market(
    market: IntraHourMarket,
    path: Path,
    models: Sequence[LoadedModel],
    profile: Profile,
    report: Evaluation,
) -> SeriesReport:
    spec = profile.battery
    first = HISTORY_HOURS
    if market.hours <= first:
        raise ValueError(f"{path}: {market.hours} hours; a 5-minute evaluation needs more than 48")
    cadence = profile.cadence
    optimum_usd = slot_perfect_foresight(market, spec, first, cadence=cadence).value_usd
    entry = SeriesReport(
        market.name,
        str(path),
        price_file_sha256(path),
        format_iso_utc(market.hour_start_utc(first)),
        format_iso_utc(market.hour_start_utc(market.hours)),
        market.hours - first,
        optimum_usd,
    )
    policies = {"day_ahead_mpc (hourly)": hourly_day_ahead_mpc(spec, market)}
    for estimate in ESTIMATES:
        policies[f"nowcast_mpc {estimate}"] = nowcast_mpc(spec, estimate, cadence=cadence)
    for model in models:  # the planner a bundle's deviation model drives, beside its network
        deviation = model.policy.deviation_model
        if deviation is not None and cadence == FIVE_MINUTES:
            policies[f"sdp_mpc ({model.name}'s model)"] = sdp_mpc(spec, deviation)
    for name, decide in policies.items():
        usd = slot_rollout(market, spec, decide, first, cadence=cadence).profit_usd
        entry.entries.append(Entry(name, "baseline", usd, _pct(usd, optimum_usd)))
    assert profile.slot_observation is not None
    for model in models:  # each bundle's own deviation model, when its hint plans on one
        deviation = model.policy.deviation_model
        builder = SlotObservationBuilder(profile.slot_observation, spec, cadence, deviation)
        decide = slot_policy_decide(builder, model.policy.forward)
        rollout = slot_rollout(market, spec, decide, first, cadence=cadence)
        report.slot_rollouts[(market.name, model.name)] = rollout
        usd = rollout.profit_usd
        trained_here = model.training_sha256 == entry.sha256
        entry.entries.append(
            Entry(model.name, "model", usd, _pct(usd, optimum_usd), None, trained_here)
        )
    return entry
