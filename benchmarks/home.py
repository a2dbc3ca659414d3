"""The battery behind the meter: what each rule saves on a synthetic household's bill, with the
battery allowed to export everything ("full") and nothing ("none"), against perfect foresight.

Two markets, both from the shared data, read by the product's own parsers:

- 5-minute: ComEd's real prints of July 2024 with PJM's COMED-zone day-ahead prices
  (simulator/evaluation/print_market.py), scored on the benchmarks' test halves Jul 1–15 and
  Jul 16–31; every 5-minute step decided, the household metered every 5 minutes.
- hourly: PJM-RTO real-time prices of 2016 with their day-ahead twin (a realistic real-time
  year, not ComEd's own: see ../shared's PROVENANCE), the household metered hourly — the
  year `rtp-battery savings` is timed on (docs/HOME.md).

Households (simulator/world/household.py, seed 0; on the prints one series from a week before
the market, the same as benchmarks/home_agents.py's): `DEFAULT_HOUSEHOLD` (no PV) and
`SOLAR_HOUSEHOLD` (7 kW DC rooftop PV). Battery: the paper's (13.5 kWh, 5 kW, loss-free), grid
charging on. Each cell: $ saved on the hourly supply charge over the period, and % of the
perfect-foresight savings (the energy left at the end worth nothing, so 100 % is the most any
rule could save on the bill). Rules: the day-ahead planner (plans the published day-ahead
prices and a 7-day load forecast), and on prints `nowcast_mpc` and `sdp_mpc` behind the meter
(the stochastic DP on the deviation model chosen and fitted on June's prints alone, as
benchmarks/sdp.py's "fit Jun 1–30"; it plans the same load forecast).

    OPENBLAS_NUM_THREADS=1 python benchmarks/home.py

Prints the tables and writes benchmarks/results/home.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from controller.core.battery import PAPER_BATTERY
from controller.core.deviation_model import DeviationModel, choose_deviation_model
from controller.core.home import HomeRule
from controller.core.intra_hour import IntraHourMarket
from controller.core.prices import HourlyPriceSeries
from controller.core.timestamps import HOUR_S
from controller.price_files import load_price_file
from simulator.evaluation.print_market import load_market, periods
from simulator.evaluation.savings import PERFECT, SavingsReport, savings_report
from simulator.shared_data import shared_data_dir
from simulator.world.household import (
    DEFAULT_HOUSEHOLD,
    SOLAR_HOUSEHOLD,
    HouseholdSpec,
    synthesize_household,
)

RESULTS = Path(__file__).parent / "results" / "home.md"
RULES = (HomeRule("full"), HomeRule("none"))
HOUSEHOLDS = (DEFAULT_HOUSEHOLD, SOLAR_HOUSEHOLD)
POLICIES = (PERFECT, "day-ahead planner", "nowcast_mpc", "sdp_mpc")
WEEK_S = 7 * 24 * HOUR_S


def _cell(report: SavingsReport, name: str) -> str:
    found = [p for p in report.policies if p.name == name]
    if not found:
        return "—"
    policy = found[0]
    return f"${policy.savings_usd:,.2f} ({policy.pct_of_perfect:.1f} %)"


def _table(title: str, rows: list[tuple[str, SavingsReport]]) -> list[str]:
    head = ["household", "export", "bill without", *POLICIES, "s"]
    lines = [f"### {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, report in rows:
        seconds = sum(p.seconds for p in report.policies)
        cells = [label, str(report.rule["export"]), f"${report.bill_without_usd:,.2f}"]
        cells += [_cell(report, name) for name in POLICIES] + [f"{seconds:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return [*lines, ""]


def _print_period(
    market: IntraHourMarket,
    first_hour: int,
    last_hour: int,
    household: HouseholdSpec,
    deviation: DeviationModel,
) -> list[tuple[str, SavingsReport]]:
    # the market from 48 hours before the period: the slot view's history; the household's
    # one series from a week before the market (the same draws as benchmarks/home_agents.py)
    prints = _cut(market, first_hour - 48, last_hour)
    end = market.hour_start_utc(market.hours)
    load = synthesize_household(market.start_utc - WEEK_S, end, household, seed=0, interval_s=300)
    return [
        (
            household.name,
            savings_report(
                prints,
                market.day_ahead,
                load,
                rule,
                PAPER_BATTERY,
                ("ComEd 5-minute prints", household.name),
                False,
                deviation=deviation,
            ),
        )
        for rule in RULES
    ]


def _cut(market: IntraHourMarket, first_hour: int, last_hour: int) -> IntraHourMarket:
    return IntraHourMarket(
        market.hour_start_utc(first_hour),
        market.prints_cents_per_kwh[first_hour:last_hour],
        market.billed_cents_per_kwh[first_hour:last_hour],
        market.day_ahead,
        market.name,
    )


def _year(
    prices: HourlyPriceSeries, day_ahead: HourlyPriceSeries, household: HouseholdSpec
) -> list[tuple[str, SavingsReport]]:
    load = synthesize_household(prices.start_utc - WEEK_S, prices.end_utc, household, 0, 3600)
    return [
        (
            household.name,
            savings_report(
                prices,
                day_ahead,
                load,
                rule,
                PAPER_BATTERY,
                ("PJM-RTO 2016", household.name),
                False,
            ),
        )
        for rule in RULES
    ]


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    started = time.perf_counter()
    market = load_market()
    split = periods(market)
    june = (split["train Jun 1–20"][0], split["validation Jun 21–30"][1])
    deviation = choose_deviation_model(market, *june).model
    lines = [__doc__.split("\n\n    OPENBLAS")[0], ""]
    for label in ("test Jul 1–15", "test Jul 16–31"):
        first, last = split[label]
        rows = [row for h in HOUSEHOLDS for row in _print_period(market, first, last, h, deviation)]
        lines += _table(f"5-minute prints, {label}", rows)
    comed = shared_data_dir() / "comed"
    prices = load_price_file(comed / "pjm_rto_rt_hourly_2016.csv")
    day_ahead = load_price_file(comed / "pjm_rto_dayahead_hourly_2016.csv")
    rows = [
        row
        for h in HOUSEHOLDS
        for row in _year(prices.slice_utc(prices.start_utc + HOUR_S, None), day_ahead, h)
    ]
    lines += _table("hourly prices, 2016 (PJM-RTO real-time)", rows)
    lines.append(f"Whole run: {time.perf_counter() - started:.0f} s on this machine.")
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.write_text(text, encoding="utf-8")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
