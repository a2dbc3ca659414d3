"""`rtp-battery prices fetch`: ComEd's history as price CSVs (5-minute prints averaged hourly)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from controller.settings import COMED_API_URL

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers


def add_prices(sub: Subparsers) -> None:
    """The `prices` command group's parser."""
    p = sub.add_parser("prices", help="get ComEd prices")
    prices_sub = p.add_subparsers(dest="prices_command", required=True)
    f = prices_sub.add_parser(
        "fetch",
        help="download ComEd 5-minute prices and write an hourly price CSV",
        description="Download ComEd Hourly Pricing 5-minute prices (type=5minutefeed with "
        "datestart/dateend in America/Chicago time) for local days START..END inclusive, month by "
        "month, average them to hourly prices and write OUT/comed_hourly_START_END.csv. Complete "
        "months are cached under OUT/cache (or --cache-dir), so a re-run downloads nothing. "
        "With --day-ahead it downloads ComEd's day-ahead prices instead (rrtp/ServletFeed "
        "type=daynexttoday, one request per day) into OUT/comed_day_ahead_hourly_START_END.csv "
        "— the input of the day-ahead profiles (da).",
    )
    f.add_argument(
        "--day-ahead", action="store_true", help="fetch the day-ahead prices of those days"
    )
    f.add_argument("--start", required=True, help="first local day, YYYY-MM-DD")
    f.add_argument("--end", required=True, help="last local day, YYYY-MM-DD (inclusive)")
    f.add_argument("--out", type=Path, required=True, help="output directory")
    f.add_argument(
        "--base-url",
        default=COMED_API_URL,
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
    from controller.adapters.comed.archive import FetchOptions, fetch_day_ahead_to_csv, fetch_to_csv

    fetch = fetch_day_ahead_to_csv if args.day_ahead else fetch_to_csv
    path = fetch(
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
