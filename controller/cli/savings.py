"""`rtp-battery savings` and `rtp-battery home import|synthesize`: what a battery would have
saved on a home's ComEd bill, from the owner's own meter data (docs/HOME.md)."""

from __future__ import annotations

import argparse
import time
from datetime import date
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers
    from controller.core.home import HomeRule
    from controller.core.home_energy import NetLoad
    from controller.core.intra_hour import IntraHourMarket
    from controller.core.prices import HourlyPriceSeries
    from controller.core.profiles import Profile
    from simulator.evaluation.savings import HomePolicy

__all__ = ["add_home", "add_savings"]

EXPORT_HELP = (
    "what may leave the house: full = battery and PV energy (Tesla's battery_ok); solar_only = "
    "PV only, the battery covers the home's net load (pv_only, and a Powerwall in self-powered "
    "mode); none = nothing, surplus PV is curtailed (never). Default full"
)


def add_savings(sub: Subparsers) -> None:
    """The `savings` command's parser."""
    p = sub.add_parser(
        "savings",
        help="what a battery would have saved on your ComEd bill",
        description="For a range of your metered load (and PV) and ComEd's prices: the "
        "Hourly Pricing supply charge without a battery and with one, under perfect foresight "
        "(the most any rule could save), the day-ahead planner (with --day-ahead) and, on "
        "5-minute prints, nowcast_mpc — per Chicago month, in $ and %% of perfect, with a "
        "plot. It counts the hourly supply price only; delivery, capacity and transmission "
        "charges and taxes are left out (docs/HOME.md says why).",
    )
    p.add_argument(
        "--prices",
        type=Path,
        required=True,
        help="ComEd prices: an hourly CSV, or a 5-minute CSV (then every 5-minute step is "
        "decided) — from `rtp-battery prices fetch`",
    )
    p.add_argument(
        "--day-ahead",
        help="day-ahead price CSV ('same' = the --prices file is day-ahead-priced); adds the "
        "day-ahead planner, and nowcast_mpc on 5-minute prices",
    )
    p.add_argument(
        "--load",
        type=Path,
        required=True,
        help="your load: interval_end_utc,load_kwh[,pv_kwh] (docs/HOME.md), or a Green Button "
        "download (ESPI XML or the utility's CSV) as it is",
    )
    p.add_argument("--pv", type=Path, help="PV in its own file: interval_end_utc,pv_kwh")
    _add_rules(p)
    p.add_argument("--start", help="first Chicago day YYYY-MM-DD (default: where data starts)")
    p.add_argument("--end", help="last Chicago day YYYY-MM-DD, inclusive")
    p.add_argument(
        "--out",
        type=Path,
        default=Path("savings"),
        help="write savings.md, savings.json and savings.png here (default ./savings)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_savings)


def _add_rules(p: argparse.ArgumentParser) -> None:
    """The battery and the owner's rules (and a trained home bundle)."""
    p.add_argument(
        "--export", choices=["full", "solar_only", "none"], default=None, help=EXPORT_HELP
    )
    p.add_argument(
        "--bundle",
        type=Path,
        help="add a trained home bundle's row, with --day-ahead: models/da5-home on 5-minute "
        "--prices, models/da-home on hourly ones; --export then defaults to the rule it was "
        "trained for",
    )
    p.add_argument(
        "--no-grid-charging", action="store_true", help="the battery charges from surplus PV only"
    )
    p.add_argument(
        "--profile",
        default="paper",
        help="the battery's profile: paper (13.5 kWh, 5 kW, loss-free; default) or "
        "lossy (90 %% round trip, 1 ¢/kWh wear, 10 %% reserve)",
    )
    p.add_argument(
        "--reserve-percent",
        type=float,
        default=0.0,
        help="backup reserve, as the daemon's battery.reserve_percent",
    )


def _cmd_savings(args: argparse.Namespace) -> int:
    from controller.core.profiles import get_profile, with_reserve
    from simulator.evaluation.savings import savings_report
    from simulator.evaluation.savings_output import format_table, write_report

    started = time.perf_counter()
    policy, trained = _policy(args.bundle)
    profile = trained or get_profile(args.profile)
    spec = with_reserve(profile, args.reserve_percent).battery
    rule = _rule(args, trained)
    prices, day_ahead = _prices(args)
    report = savings_report(
        prices,
        day_ahead,
        _load(args),
        rule,
        spec,
        (args.prices.name, args.load.name),
        progress=not args.no_progress,
        policy=policy,
    )
    print(format_table(report), end="")
    for path in write_report(report, args.out):
        print(f"wrote {path}")
    print(f"in {time.perf_counter() - started:.1f} s")
    return 0


def _rule(args: argparse.Namespace, trained: Profile | None) -> HomeRule:
    """--export / --no-grid-charging; with a bundle, its own rule unless they say otherwise
    (and then they must agree with it)."""
    from controller.core.home import HomeRule

    home = trained.home if trained is not None else None
    export = args.export or (home.export if home is not None else "full")
    rule = HomeRule(export, grid_charging=not args.no_grid_charging)
    if home is not None and home != rule:
        raise ValueError(
            f"{args.bundle} was trained for export {home.export} with grid charging "
            f"{'on' if home.grid_charging else 'off'}; leave out --export / --no-grid-charging "
            "or give a bundle trained for yours"
        )
    return rule


def _policy(bundle: Path | None) -> tuple[HomePolicy | None, Profile | None]:
    """A home bundle's row and the profile it was trained for (None, None without one)."""
    if bundle is None:
        return None, None
    from simulator.evaluation.savings import load_home_policy

    return load_home_policy(bundle, f"{bundle.name} (trained)")


def _bounds(args: argparse.Namespace) -> tuple[int | None, int | None]:
    from controller.core.day_ahead import local_day_bounds_utc

    start = local_day_bounds_utc(date.fromisoformat(args.start))[0] if args.start else None
    end = local_day_bounds_utc(date.fromisoformat(args.end))[1] if args.end else None
    return start, end


def _prices(
    args: argparse.Namespace,
) -> tuple[HourlyPriceSeries | IntraHourMarket, HourlyPriceSeries | None]:
    """The hourly series, or the 5-minute market, cut to --start/--end."""
    from controller.core.intra_hour import IntraHourMarket
    from controller.price_files import (
        is_print_file,
        load_day_ahead_file,
        load_price_file,
        load_print_file,
    )
    from simulator.evaluation.savings import SLOT_HISTORY_HOURS

    start, end = _bounds(args)
    day_ahead = None
    if args.day_ahead == "same":
        day_ahead = load_price_file(args.prices)
    elif args.day_ahead:
        day_ahead = load_day_ahead_file(Path(args.day_ahead))
    if not is_print_file(args.prices):
        return load_price_file(args.prices).slice_utc(start, end), day_ahead
    prints = load_print_file(args.prices)
    first, last = prints.first_end_utc - 300, prints.interval_end_utc(len(prints) - 1)
    # the 48 hours before --start are the slot views' history, not decided
    history_from = None if start is None else start - SLOT_HISTORY_HOURS * 3600
    prints = prints.hours_between(max(first, history_from or first), end or last)
    if day_ahead is None:
        return IntraHourMarket.from_prints(prints), None
    return IntraHourMarket.over_day_ahead(prints, day_ahead), day_ahead


def _load(args: argparse.Namespace) -> NetLoad:
    from controller.core.home_energy import CombinedEnergy
    from controller.home_files import load_home_file

    load = load_home_file(args.load)
    if args.pv is None:
        return load
    if load.has_pv:
        raise ValueError(f"{args.load} has a pv_kwh column already; leave out --pv")
    pv = load_home_file(args.pv)
    if pv.load_kwh.any():
        raise ValueError(
            f"{args.pv} has load in it: --pv takes a PV-only file (interval_end_utc,pv_kwh)"
        )
    return CombinedEnergy(load, pv)


def add_home(sub: Subparsers) -> None:
    """The `home` command group's parser: bring a home's load into the load format."""
    p = sub.add_parser("home", help="a home's load and PV: import your meter data, or make one")
    home_sub = p.add_subparsers(dest="home_command", required=True)
    i = home_sub.add_parser(
        "import",
        help="convert a Green Button download to the load format",
        description="Read an interval-usage download in the Green Button format (ComEd's "
        "'Green Button Download My Data': ESPI XML, or the utility's CSV export) and write "
        "interval_end_utc,load_kwh[,pv_kwh]. Energy the meter received from the home "
        "(exported) becomes pv_kwh: the meter only knows the net, which is all the battery "
        "model uses.",
    )
    i.add_argument("file", type=Path, help="the downloaded .xml or .csv")
    i.add_argument("--out", type=Path, required=True, help="the load CSV to write")
    i.set_defaults(func=_cmd_home_import)
    s = home_sub.add_parser(
        "synthesize",
        help="write a seeded synthetic household's load (and PV)",
        description="A synthetic Chicago household (daily and weekly shape, summer air "
        "conditioning, optional rooftop PV from a clear-sky model): the demo's and the "
        "benchmarks' home. Its parameters and their sources: simulator/world/household.py. "
        "PV needs the simulator extra (pvlib): pip install 'rtp-battery[sim]'.",
    )
    s.add_argument("--start", required=True, help="first Chicago day YYYY-MM-DD")
    s.add_argument("--end", required=True, help="last Chicago day YYYY-MM-DD, inclusive")
    s.add_argument("--pv-kw", type=float, default=0.0, help="rooftop PV, kW DC (default none)")
    s.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    s.add_argument(
        "--interval",
        choices=["5min", "hour"],
        default="5min",
        help="metered interval (default 5min)",
    )
    s.add_argument("--out", type=Path, required=True, help="the load CSV to write")
    s.set_defaults(func=_cmd_home_synthesize)


def _cmd_home_import(args: argparse.Namespace) -> int:
    from controller.home_files import load_home_file, save_home_file

    energy = load_home_file(args.file)
    save_home_file(energy, args.out)
    load_kwh, pv_kwh = energy.total_kwh()
    print(
        f"wrote {args.out}: {len(energy)} intervals of {energy.interval_s // 60} min, load "
        f"{load_kwh:,.1f} kWh, received {pv_kwh:,.1f} kWh"
    )
    return 0


def _cmd_home_synthesize(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from controller.home_files import save_home_file
    from simulator.world.household import DEFAULT_HOUSEHOLD, synthesize_household

    start, end = _bounds(args)
    assert start is not None and end is not None  # both are required options
    spec = replace(DEFAULT_HOUSEHOLD, pv_kw_dc=args.pv_kw)
    interval_s = 300 if args.interval == "5min" else 3600
    energy = synthesize_household(start, end, spec, seed=args.seed, interval_s=interval_s)
    save_home_file(energy, args.out)
    load_kwh, pv_kwh = energy.total_kwh()
    print(f"wrote {args.out}: load {load_kwh:,.1f} kWh, PV {pv_kwh:,.1f} kWh")
    return 0
