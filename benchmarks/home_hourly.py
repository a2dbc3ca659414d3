"""The hourly home bundle (`models/da-home`) against the planners, on hourly prices.

`rtp-battery savings` on a year of hourly prices adds this bundle's row (docs/HOME.md). It is
`da5-home`'s agent deciding whole hours, each hour's prints its billed mean (profile `da-home`,
`make hourly-home-model`): trained on ComEd's hourly means of Jun 1–20 2024 with the synthetic
household metered hourly, its checkpoint chosen on Jun 21–30. Scored here out of sample:

- ComEd's hourly means of Jul 1–15 and Jul 16–31 2024, with PJM's COMED-zone day-ahead prices;
- PJM-RTO's real-time year 2016 with its day-ahead twin (another market and year: the year
  benchmarks/home.py and docs/HOME.md time `savings` on).

The home: `DEFAULT_HOUSEHOLD` (simulator/world/household.py, seed 0, hourly reads), the paper
battery, export "none" and grid charging (the bundle's rule). Rows, each as `savings` reports
them ($ saved on the hourly supply charge, % of perfect foresight with the energy left at the
end worth nothing), all over the same hours: perfect foresight, the day-ahead planner, the
home `nowcast_mpc` at the hourly step (the bundle's plan hint: its untrained network decides
exactly this), and the bundle.

    OPENBLAS_NUM_THREADS=1 python benchmarks/home_hourly.py

Prints the table and writes benchmarks/results/home_hourly.md.
"""

from __future__ import annotations

import argparse
import time
from datetime import date
from pathlib import Path

from controller.core.battery import PAPER_BATTERY
from controller.core.cadence import HOURLY
from controller.core.day_ahead import local_day_bounds_utc
from controller.core.home import HomeBattery, HomeRule
from controller.core.home_energy import HomeEnergy
from controller.core.home_nowcast import HomeNowcastRule
from controller.core.home_rollout import HomeMarket, home_rollout
from controller.core.intra_hour import IntraHourMarket
from controller.core.nowcast import Estimate
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import HOUR_S
from controller.price_files import load_price_file
from simulator.evaluation.savings import (
    PERFECT,
    SLOT_HISTORY_HOURS,
    HomePolicy,
    load_home_policy,
    savings_report,
)
from simulator.shared_data import shared_data_dir
from simulator.world.household import DEFAULT_HOUSEHOLD, synthesize_household

RESULTS = Path(__file__).parent / "results" / "home_hourly.md"
BUNDLE = Path(__file__).resolve().parents[1] / "models" / "da-home"
RULE = HomeRule("none")
HINT = "home nowcast_mpc, hourly (the hint)"
COLUMNS = (PERFECT, "day-ahead planner", HINT, "models/da-home")
WEEK_S = 7 * 86_400


def _policy() -> HomePolicy:
    return load_home_policy(BUNDLE, "models/da-home")[0]


def _utc(day: str) -> int:
    return local_day_bounds_utc(date.fromisoformat(day))[0]


def _hint_usd(
    prices: HourlyPriceSeries,
    day_ahead: HourlyPriceSeries,
    load: HomeEnergy,
    estimate: Estimate | float = 0.0,
) -> float:
    """The hint's savings over the report's hours (the bundle's step-0 network, as a rule;
    `estimate`: its nowcast rule for the decided hour, the bundle's is 0)."""
    first = SLOT_HISTORY_HOURS
    market = HomeMarket.over_hours(
        prices.prices_cents_per_kwh, prices.start_utc, load, HOURLY, first, len(prices)
    )
    history = load.net_kwh(market.start_utc - WEEK_S, 7 * 24, HOUR_S)
    battery = HomeBattery(PAPER_BATTERY, RULE, HOURLY)
    prints = IntraHourMarket.from_hourly(prices, day_ahead)
    rule = HomeNowcastRule(battery, prints, market, first, estimate, history_net_kwh=history)
    return home_rollout(battery, market, rule).total_savings_usd


def _household(prices: HourlyPriceSeries) -> HomeEnergy:
    return synthesize_household(
        prices.start_utc - WEEK_S, prices.end_utc, DEFAULT_HOUSEHOLD, 0, HOUR_S
    )


def _row(label: str, prices: HourlyPriceSeries, day_ahead: HourlyPriceSeries) -> str:
    started = time.perf_counter()
    load = _household(prices)
    report = savings_report(
        prices,
        day_ahead,
        load,
        RULE,
        PAPER_BATTERY,
        (label, DEFAULT_HOUSEHOLD.name),
        False,
        _policy(),
    )
    best = report.policies[0].savings_usd
    found = {p.name: p.savings_usd for p in report.policies}
    found[HINT] = _hint_usd(prices, day_ahead, load)
    cells = [f"${found[name]:,.2f} ({100 * found[name] / best:.1f} %)" for name in COLUMNS]
    seconds = time.perf_counter() - started
    return (
        f"| {label} | ${report.bill_without_usd:,.2f} | "
        + " | ".join(cells)
        + f" | {seconds:.0f} |"
    )


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    comed = shared_data_dir() / "comed"
    hourly = load_price_file(comed / "comed_rt_hourly_2024_may_jul.csv")
    day_ahead = load_price_file(comed / "pjm_comed_dayahead_hourly_2024_jun_jul.csv")
    history = SLOT_HISTORY_HOURS * HOUR_S
    lines = [__doc__.split("\n\n    OPENBLAS")[0], ""]
    head = ["prices", "bill without", *COLUMNS, "s"]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, first, last in (
        ("ComEd hourly, Jul 1–15 2024", "2024-07-01", "2024-07-16"),
        ("ComEd hourly, Jul 16–31 2024", "2024-07-16", "2024-08-01"),
    ):
        prices = hourly.slice_utc(_utc(first) - history, _utc(last))
        lines.append(_row(label, prices, day_ahead))
    rto = load_price_file(comed / "pjm_rto_rt_hourly_2016.csv")
    rto_day_ahead = load_price_file(comed / "pjm_rto_dayahead_hourly_2016.csv")
    lines.append(
        _row("PJM-RTO 2016 (the year)", rto.slice_utc(rto.start_utc + HOUR_S, None), rto_day_ahead)
    )
    validation = hourly.slice_utc(_utc("2024-06-21") - history, _utc("2024-07-01"))
    load = _household(validation)
    rules: tuple[Estimate | float, ...] = (0.0, "last_day_ahead")
    by_rule = {rule: _hint_usd(validation, day_ahead, load, rule) for rule in rules}
    lines += [
        "",
        "The hint's rule for the decided hour, chosen on the validation days Jun 21–30 2024 "
        f"(hourly): its day-ahead price (estimate 0) ${by_rule[0.0]:.2f}, `last_day_ahead` "
        f"(the 5-minute agents' rule) ${by_rule['last_day_ahead']:.2f}.",
        "",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.write_text(text, encoding="utf-8")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
