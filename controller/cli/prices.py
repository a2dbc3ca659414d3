"""`rtp-battery prices fetch|import`: ComEd's history as 5-minute and hourly price CSVs."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from controller.adapters.comed.settings import COMED_API_URL

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers

__all__ = ["add_prices"]


def add_prices(sub: Subparsers) -> None:
    """The `prices` command group's parser."""
    p = sub.add_parser("prices", help="get ComEd prices")
    prices_sub = p.add_subparsers(dest="prices_command", required=True)
    f = prices_sub.add_parser(
        "fetch",
        help="download ComEd 5-minute prices and write 5-minute and hourly price CSVs",
        description="Download ComEd Hourly Pricing 5-minute prices (type=5minutefeed with "
        "datestart/dateend in America/Chicago time) for local days START..END inclusive, month by "
        "month, and write them as OUT/comed_5min_START_END.csv (one row per 5-minute interval, "
        "a missing print as an empty price) and their hourly means as "
        "OUT/comed_hourly_START_END.csv. Complete "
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
    _add_import(prices_sub)


def _add_import(prices_sub: Subparsers) -> None:
    i = prices_sub.add_parser(
        "import",
        help="turn a saved ComEd raw export into 5-minute and hourly price CSVs",
        description="Read ComEd's raw 5-minute export (`millisUTC:price` items separated by "
        "commas, several exports joined by `,,`, as the API's format=text answers) and write "
        "OUT/comed_5min_FIRST_LAST.csv (every 5-minute interval of the whole hours covered, a "
        "missing print as an empty price) and OUT/comed_hourly_FIRST_LAST.csv (each hour's mean "
        "of the prints it has, with their count). Prints of the same instant in two exports "
        "must agree; implausible prints (not finite, beyond ±1000 ¢) are dropped and counted.",
    )
    i.add_argument(
        "--comed-raw", type=Path, required=True, metavar="FILE", help="the raw export to read"
    )
    i.add_argument("--out", type=Path, required=True, help="output directory")
    i.add_argument(
        "--interval-stamp",
        choices=["end", "start"],
        default="end",
        help="whether a print's millisUTC marks the end (default) or start of its interval",
    )
    i.add_argument(
        "--min-prints",
        type=int,
        default=10,
        help="report hours with fewer prints than this, the live daemon's rule (default 10)",
    )
    i.set_defaults(func=_cmd_prices_import)


def _cmd_prices_import(args: argparse.Namespace) -> int:
    from controller.adapters.comed.archive import import_raw_export

    result = import_raw_export(args.comed_raw, args.out, args.interval_stamp, args.min_prints)
    print(
        f"wrote {result.five_minute_path} ({result.prints} prints, {result.missing_prints} missing)"
    )
    print(f"wrote {result.hourly_path} ({result.hours} hours)")
    if result.implausible_prints:
        print(f"dropped {result.implausible_prints} implausible prints")
    if result.hours_below_rule:
        print(
            f"{result.hours_below_rule} hours have fewer than {args.min_prints} prints: their "
            "mean is written with its n_intervals; live, such an hour counts at that mean "
            "only once it has settled (the hourly cadence idles the hour after it)"
        )
    return 0


def _cmd_prices_fetch(args: argparse.Namespace) -> int:
    from controller.price_files import load_price_file
    from controller.registry import PRICE_ARCHIVES

    archive = PRICE_ARCHIVES["comed"](args.base_url, args.interval_stamp, args.timeout, None)
    days = (args.start, args.end, args.out)
    progress = not args.no_progress
    if args.day_ahead:
        path = archive.day_ahead_to_csv(*days, cache_dir=args.cache_dir, progress=progress)
        print(f"wrote {path} ({len(load_price_file(path))} day-ahead hours)")
        return 0
    result = archive.prints_to_csv(*days, cache_dir=args.cache_dir, progress=progress)
    if result.five_minute_path is None:
        print("ComEd had no 5-minute prints for those days: no 5-minute file written")
    else:
        print(
            f"wrote {result.five_minute_path} ({result.prints} prints, "
            f"{result.missing_prints} missing)"
        )
    print(f"wrote {result.hourly_path} ({result.hours} hours)")
    return 0
