"""`rtp-battery evaluate`: optimum, baselines and models on price series, with plots."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers

__all__ = ["add_evaluate"]


def add_evaluate(sub: Subparsers) -> None:
    """The `evaluate` command group's parser."""
    p = sub.add_parser(
        "evaluate",
        help="compare models, baselines and the optimum",
        description="For each price series: the perfect-foresight optimum, every "
        "causal baseline and every model, in $ and %% of perfect, with the paper's "
        "normalised cross-test score for models. With no --models it reports the "
        "optimum and the baselines. For 5-minute profiles (da5; pass --profile or a da5 "
        "bundle) the --prices files are 5-minute files, every slot is decided, and the "
        "optimum is hourly perfect foresight on the 5-minute battery.",
    )
    p.add_argument("--prices", type=Path, nargs="+", required=True, help="price CSV file(s)")
    p.add_argument("--models", type=Path, nargs="*", default=[], help="model bundle dir(s)")
    p.add_argument(
        "--day-ahead",
        type=Path,
        nargs="+",
        help="day-ahead price CSV per --prices file ('same' = the series is day-ahead-priced); "
        "adds the day-ahead MPC baseline and is required by day-ahead profiles (da)",
    )
    p.add_argument(
        "--profile",
        help="MDP profile (default: the one the --models bundles were trained for, as the "
        "daemon does; paper without --models)",
    )
    p.add_argument(
        "--reserve-percent",
        type=float,
        default=0.0,
        help="an owner's backup reserve, as the daemon's battery.reserve_percent: every "
        "policy, baseline and the optimum run with it (default 0)",
    )
    p.add_argument("--json", type=Path, help="write the report as JSON here")
    p.add_argument("--markdown", type=Path, help="write the table as Markdown here")
    p.add_argument("--plots", type=Path, help="write PNG figures into this directory")
    p.add_argument(
        "--day",
        help="local (America/Chicago) day YYYY-MM-DD for the day plot "
        "(default: the day with the widest price range in the first series)",
    )
    p.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from controller.core.profiles import get_profile, with_reserve
    from simulator.evaluation import evaluate as ev

    trained = get_profile(args.profile or _bundles_profile(args.models))
    if trained.home is not None:
        raise ValueError(
            f"profile {trained.name} is a battery behind the meter: score it on a home's load "
            "with `rtp-battery savings --bundle DIR` (docs/HOME.md)"
        )
    models = ev.load_models(args.models, trained)
    profile = with_reserve(trained, args.reserve_percent)
    if profile.cadence.decides_inside_the_hour:
        from simulator.evaluation.evaluate_slots import evaluate_slots

        if args.plots:
            raise ValueError("--plots draws hourly rollouts; leave it out for 5-minute profiles")
        report = evaluate_slots(args.prices, models, profile, args.day_ahead)
    else:
        report = ev.evaluate(args.prices, models, profile, args.day_ahead)
    print(ev.format_table(report))
    if args.json:
        ev.write_json(report, args.json)
        print(f"wrote {args.json}")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(ev.format_markdown(report), encoding="utf-8")
        print(f"wrote {args.markdown}")
    if args.plots:
        from simulator.evaluation import plots

        for path in plots.write_all(report, args.models, args.plots, args.day):
            print(f"wrote {path}")
    return 0


def _bundles_profile(bundles: Sequence[Path]) -> str:
    """The profile every bundle's manifest names (paper when there are none)."""
    from controller.model.bundle import read_manifest

    profiles = {read_manifest(bundle).profile for bundle in bundles}
    if len(profiles) > 1:
        raise ValueError(
            f"the --models bundles were trained for different profiles {sorted(profiles)}; "
            "evaluate one profile at a time (or pass --profile)"
        )
    return profiles.pop() if profiles else "paper"
