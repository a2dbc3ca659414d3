"""The `rtp-battery` command line. Heavy imports (torch, SB3) happen inside each command so
`--help` stays instant; every known failure exits 2 with one line saying what to do."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from controller.errors import RtpBatteryError


def _add_train(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "train",
        help="train a DQN agent on a price series (paper protocol)",
        description="Train an SB3 DQN agent with the paper protocol: SB3 defaults, "
        "lr 1e-4, the series on a loop, greedy full-series evaluation every "
        "--eval-every steps, best evaluation kept. Writes a model bundle "
        "OUT/{policy.zip,manifest.json,training_curve.csv}.",
    )
    p.add_argument("--prices", type=Path, required=True, help="training price CSV (gap-free)")
    p.add_argument("--out", type=Path, required=True, help="bundle directory to write")
    p.add_argument("--steps", type=int, default=200_000, help="training steps (default 200000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--eval-every",
        type=int,
        default=10_000,
        help="greedy evaluation interval in steps (default 10000)",
    )
    p.add_argument("--learning-rate", type=float, default=1e-4, help="Adam lr (default 1e-4)")
    p.add_argument("--profile", default="paper", help="MDP profile: paper (default) or lossy")
    p.add_argument("--name", default="", help="bundle name (default: OUT's directory name)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from simulator.train import TrainConfig, train

    manifest = train(
        TrainConfig(
            prices=args.prices,
            out=args.out,
            steps=args.steps,
            seed=args.seed,
            eval_every=args.eval_every,
            learning_rate=args.learning_rate,
            profile=args.profile,
            name=args.name,
            progress=not args.no_progress,
        )
    )
    ev = manifest.evaluation
    print(
        f"wrote {args.out}: best greedy evaluation ${ev['best_profit_usd']:.2f} at step "
        f"{ev['best_step']} = {ev['best_pct_of_optimum']:.1f} % of the perfect-foresight "
        f"optimum (${ev['optimum_usd']:.2f})"
    )
    return 0


def _add_evaluate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "evaluate",
        help="compare models, baselines and the optimum",
        description="For each price series: the perfect-foresight optimum, every "
        "causal baseline and every model, in $ and %% of perfect, with the paper's "
        "normalised cross-test score for models. With no --models it reports the "
        "optimum and the baselines.",
    )
    p.add_argument("--prices", type=Path, nargs="+", required=True, help="price CSV file(s)")
    p.add_argument("--models", type=Path, nargs="*", default=[], help="model bundle dir(s)")
    p.add_argument("--profile", default="paper", help="MDP profile (default paper)")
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
    from controller.core.profiles import get_profile
    from simulator import evaluate as ev

    profile = get_profile(args.profile)
    report = ev.evaluate(args.prices, ev.load_models(args.models, profile), profile)
    print(ev.format_table(report))
    if args.json:
        ev.write_json(report, args.json)
        print(f"wrote {args.json}")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(ev.format_markdown(report), encoding="utf-8")
        print(f"wrote {args.markdown}")
    if args.plots:
        from simulator import plots

        for path in plots.write_all(report, args.models, args.plots, args.day):
            print(f"wrote {path}")
    return 0


def _add_prices(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("prices", help="get ComEd prices")
    prices_sub = p.add_subparsers(dest="prices_command", required=True)
    f = prices_sub.add_parser(
        "fetch",
        help="download ComEd 5-minute prices and write an hourly price CSV",
        description="Download ComEd Hourly Pricing 5-minute prices (type=5minutefeed with "
        "datestart/dateend in America/Chicago time) for local days START..END inclusive, month by "
        "month, average them to hourly prices and write OUT/comed_hourly_START_END.csv. Complete "
        "months are cached under OUT/cache (or --cache-dir), so a re-run downloads nothing.",
    )
    f.add_argument("--start", required=True, help="first local day, YYYY-MM-DD")
    f.add_argument("--end", required=True, help="last local day, YYYY-MM-DD (inclusive)")
    f.add_argument("--out", type=Path, required=True, help="output directory")
    f.add_argument(
        "--base-url",
        default="https://hourlypricing.comed.com/api",
        help="API base URL (default ComEd's; point it at a simulator or fixture server)",
    )
    f.add_argument("--cache-dir", type=Path, help="month cache directory (default OUT/cache)")
    f.add_argument(
        "--interval-stamp",
        choices=["end", "start"],
        default="end",
        help="whether a 5-minute print's millisUTC marks the end (default) or start "
        "of its interval",
    )
    f.add_argument("--timeout", type=float, default=30.0, help="read timeout in seconds")
    f.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    f.set_defaults(func=_cmd_prices_fetch)


def _cmd_prices_fetch(args: argparse.Namespace) -> int:
    from controller.price_archive import FetchOptions, fetch_to_csv

    path = fetch_to_csv(
        FetchOptions(
            start_day=args.start,
            end_day=args.end,
            out_dir=args.out,
            base_url=args.base_url,
            cache_dir=args.cache_dir,
            interval_stamp=args.interval_stamp,
            read_timeout_s=args.timeout,
            progress=not args.no_progress,
        )
    )
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (also used to test --help)."""
    parser = argparse.ArgumentParser(
        prog="rtp-battery",
        description="Home-battery controller for ComEd Hourly Pricing: train and evaluate DQN "
        "policies against the perfect-foresight optimum and forecasting baselines, and fetch "
        "ComEd prices.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_train(sub)
    _add_evaluate(sub)
    _add_prices(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rtp-battery` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (RtpBatteryError, ValueError) as error:
        print(f"rtp-battery: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
