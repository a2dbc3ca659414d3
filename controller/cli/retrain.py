"""`rtp-battery retrain`: a candidate on recent prices, promoted only if not worse
(simulator/evaluation/retrain.py); `--rollback` serves the previous bundle again."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from controller.cli.arguments import settings_from

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers

__all__ = ["add_retrain"]


def add_retrain(sub: Subparsers) -> None:
    """The `retrain` command's parser."""
    p = sub.add_parser(
        "retrain",
        help="train a candidate on recent ComEd prices; promote it only if it is not worse",
        description="Fetch the last [retrain] history_days of ComEd prices (and day-ahead "
        "prices for day-ahead profiles) into the state dir, train a candidate with the "
        "running bundle's profile on all but the last validation_days + evaluation_days, "
        "choose its checkpoint on the validation days, score it and the running bundle on "
        "the evaluation days, and promote it when candidate >= running - margin_usd: "
        "policy.model_dir (a symlink) switches atomically, the old bundle is kept for "
        "--rollback, and reload_command (systemctl reload) makes the daemon load it. Prints "
        "a JSON summary (kept in STATE/retrain/last.json). Up to fill_gap_hours hours "
        "without any ComEd print are interpolated (listed as filled_hours); a longer "
        "outage stops the retrain before training. policy.model_dir must be a "
        "symlink under a writable directory; the error says how to set one up.",
    )
    p.add_argument("--config", type=Path, help="the controller's TOML ($RTP_BATTERY_CONFIG)")
    p.add_argument(
        "--rollback",
        action="store_true",
        help="serve the previous bundle again (and reload) instead of retraining",
    )
    p.add_argument(
        "--now",
        help="act as if it were this ISO UTC instant (replays and tests; default: the clock)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=_cmd_retrain)


def _cmd_retrain(args: argparse.Namespace) -> int:
    from controller.core.timestamps import parse_iso_utc
    from controller.registry import price_archive
    from simulator.evaluation.retrain import retrain, rollback

    settings = settings_from(args)
    now_utc = float(parse_iso_utc(args.now)) if args.now else time.time()
    if args.rollback:
        summary = rollback(settings, now_utc)
    else:
        archive = price_archive(settings)
        summary = retrain(settings, now_utc, archive, progress=not args.no_progress)
    print(summary.to_json())
    return 1 if summary.reload.startswith("failed") else 0  # the bundle switched; say if not live
