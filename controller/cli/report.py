"""`rtp-battery report`: the ledger as a table and a PNG (controller/app/report.py)."""

from __future__ import annotations

import argparse
from datetime import date, datetime
from pathlib import Path
from typing import TYPE_CHECKING

from controller.cli.arguments import settings_from

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers

__all__ = ["add_report"]


def add_report(sub: Subparsers) -> None:
    """The `report` command's parser."""
    p = sub.add_parser(
        "report",
        help="the ledger as a table (and a PNG): profit per day next to perfect foresight",
        description="Read the controller's ledger and price store (its state_dir) and print, "
        "per Chicago day, the steps, the actions, the profit (mark to market) and what "
        "perfect foresight would have earned from the day's first charge (whole days only), "
        "with the months' totals. --plot also draws price, actions, charge, cumulative "
        "profit and the days' profit next to perfect foresight.",
    )
    p.add_argument("--config", type=Path, help="the controller's TOML ($RTP_BATTERY_CONFIG)")
    p.add_argument("--since", required=True, type=date.fromisoformat, help="first day, YYYY-MM-DD")
    p.add_argument(
        "--until", type=date.fromisoformat, help="last day, YYYY-MM-DD (default: today, Chicago)"
    )
    p.add_argument("--plot", type=Path, help="write a PNG here")
    p.set_defaults(func=_cmd_report)


def _cmd_report(args: argparse.Namespace) -> int:
    from controller.app.report import build_report, format_report
    from controller.core.profiles import get_profile
    from controller.core.timestamps import CHICAGO
    from controller.registry import price_store
    from controller.stores.ledger import Ledger

    settings = settings_from(args)
    ledger_path = settings.state_dir / "ledger.sqlite3"
    if not ledger_path.is_file():
        raise ValueError(
            f"no ledger at {ledger_path}: point --config at the controller's config (its "
            "state_dir) after the daemon has decided at least once"
        )
    until = args.until or datetime.now(CHICAGO).date()
    if until < args.since:
        raise ValueError(f"--until {until} is before --since {args.since}")
    profile = get_profile(settings.policy.resolved_profile())
    ledger = Ledger(ledger_path)
    store = price_store(settings)
    try:
        report = build_report(ledger, store, profile, args.since, until)
    finally:
        ledger.close()
        store.close()
    print(format_report(report) if report.days else f"no ledger rows {args.since}..{until}")
    if args.plot and report.steps:
        from simulator.evaluation.report_plot import report_plot

        title = f"rtp-battery {settings.site_id}: {args.since} to {until} (America/Chicago)"
        print(f"wrote {report_plot(report, args.plot, title)}")
    return 0
