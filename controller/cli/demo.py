"""`rtp-battery demo`: the whole live loop in one command (see demo_run.py)."""

from __future__ import annotations

import argparse
import logging
from datetime import date
from pathlib import Path
from typing import TYPE_CHECKING

from controller.adapters.comed.settings import COMED_API_URL

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers

__all__ = ["add_demo"]


def add_demo(sub: Subparsers) -> None:
    """The `demo` command group's parser."""
    p = sub.add_parser(
        "demo",
        help="the whole live loop in one command",
        description="Start an embedded MQTT broker (or use --broker), the replay "
        "and the real controller with the bundled model; replay a price series "
        "at full speed (5-minute prints in 5-minute lockstep for the bundled "
        "5-minute model, hours for an hourly one); print the result next to the "
        "optimum, the baselines and the offline evaluation of the same model; "
        "write PNGs (the whole replay, and for a 5-minute model its spikiest day).",
    )
    p.add_argument(
        "--prices",
        default="comed:last-30d",
        help="FILE (hourly or 5-minute CSV) | synthetic | comed:last-30d (default; "
        "falls back to synthetic when ComEd is unreachable)",
    )
    p.add_argument(
        "--day-ahead",
        help="day-ahead price CSV for a --prices FILE (needed for a 5-minute FILE; for an "
        "hourly FILE the default is FILE itself, as for a day-ahead-priced series)",
    )
    p.add_argument("--days", type=int, default=30, help="days to replay (default 30)")
    p.add_argument(
        "--start",
        type=_day,
        metavar="YYYY-MM-DD",
        help="first day to decide (America/Chicago) of a --prices FILE or synthetic series "
        "(default: the first day both FILE and its day-ahead prices cover; a day outside "
        "that is refused, naming it)",
    )
    p.add_argument("--broker", help="use this broker, mqtt://HOST:PORT (default: embedded)")
    p.add_argument("--summary", type=Path, default=Path("rtp-battery-demo/summary.json"))
    p.add_argument("--plot", type=Path, default=Path("rtp-battery-demo/replay.png"))
    p.add_argument(
        "--model",
        type=Path,
        help="model bundle (default models/default, the 5-minute da5-fit agent; "
        "models/da-hourly is the hourly da agent)",
    )
    p.add_argument("--seed", type=int, default=0, help="synthetic series seed")
    p.add_argument("--comed-base-url", default=COMED_API_URL)
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=_cmd_demo)


def _day(text: str) -> date:
    """`--start`'s day, with a message argparse prints as the usage error."""
    try:
        return date.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a day: write it YYYY-MM-DD") from None


def _cmd_demo(args: argparse.Namespace) -> int:
    from controller.cli.demo_prices import DEFAULT_MODEL, DemoOptions
    from controller.cli.demo_run import missed_steps, run_demo

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.days < 1:
        raise ValueError("--days must be at least 1")
    result = run_demo(
        DemoOptions(
            prices=args.prices,
            days=args.days,
            broker=args.broker,
            summary=args.summary,
            plot=args.plot,
            model_dir=args.model or DEFAULT_MODEL,
            comed_base_url=args.comed_base_url,
            seed=args.seed,
            progress=not args.no_progress,
            day_ahead=args.day_ahead,
            start=args.start,
        )
    )
    return 0 if missed_steps(result) == 0 else 1
