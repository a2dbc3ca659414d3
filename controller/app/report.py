"""`rtp-battery report`: the ledger for people who do not run Grafana.

Reads the daemon's own state dir (the ledger and the price store), read-only in spirit: the
only write is the price store's cache of complete hours it already keeps. Per Chicago day: the
steps, how many charged / discharged / idled, the profit (the ledger's mark-to-market rewards)
and — for whole days whose prices are all known — what perfect foresight would have earned from
the day's first charge (core/hindsight.py, the same DP as the dashboard's day gauge); per month
the same sums, with the share of perfect foresight over the days it covers.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import date, timedelta

import numpy as np
from numpy.typing import NDArray

from controller.core.battery import BatterySpec
from controller.core.cadence import Cadence
from controller.core.day_ahead import local_day_bounds_utc
from controller.core.decision import Decision
from controller.core.hindsight import hindsight_cents, home_hindsight_cents
from controller.core.home import HomeRule
from controller.core.profiles import Profile
from controller.core.timestamps import HOUR_S
from controller.stores.ledger import Ledger, PeriodSummary
from controller.stores.prices import PriceStore

__all__ = ["LedgerReport", "build_report", "day_hindsight_cents", "format_report"]


@dataclass(frozen=True)
class DayRow:
    """One Chicago day of the ledger."""

    day: date
    steps: int
    actions: dict[str, int]
    profit_usd: float
    unsettled: int
    hindsight_usd: float | None
    """Perfect foresight from the day's first charge; None for a partial or unpriced day."""
    stateless: int = 0
    """Steps decided without a battery state (never rewarded: the day cannot be judged)."""


@dataclass
class LedgerReport:
    """The days of a period, and its steps (for the table and the plot)."""

    days: list[DayRow] = field(default_factory=list)
    steps: list[tuple[Decision, float | None]] = field(default_factory=list)
    prices_cents_per_kwh: dict[int, float] = field(default_factory=dict)
    """Billed hourly means by hour start (for the plot)."""

    def months(self) -> list[MonthRow]:
        """The days summed by Chicago month."""
        months: dict[str, MonthRow] = {}
        for d in self.days:
            key = f"{d.day:%Y-%m}"
            m = months.setdefault(key, MonthRow(key))
            m.profit_usd += d.profit_usd
            if d.hindsight_usd is not None:
                m.judged_days += 1
                m.judged_profit_usd += d.profit_usd
                m.hindsight_usd += d.hindsight_usd
        return list(months.values())


@dataclass
class MonthRow:
    """A month's profit, and perfect foresight over its whole, priced days."""

    month: str
    profit_usd: float = 0.0
    judged_days: int = 0
    judged_profit_usd: float = 0.0
    hindsight_usd: float = 0.0


def day_hindsight_cents(
    ledger: Ledger,
    store: PriceStore,
    spec: BatterySpec,
    start_utc: int,
    end_utc: int,
    summary: PeriodSummary | None = None,
    home: tuple[HomeRule, Callable[[int, int], NDArray[np.float64]]] | None = None,
) -> float | None:
    """What perfect foresight would have earned over the day [start_utc, end_utc) from its
    first charge, at the day's own cadence; None unless the day is whole (every step, one
    cadence, charged, booked) and every hour of it (and the one before, the mark) is priced.
    The dashboard's day gauge (`ControlLoop`) and the report judge a day with this alone."""
    summary = summary or ledger.period_summary(start_utc, end_utc)
    if not summary.whole(start_utc, end_utc) or summary.first_charge_kwh is None:
        return None
    window = store.hourly_window(end_utc, (end_utc - start_utc) // HOUR_S + 1, end_utc)
    if any(h is None for h in window):
        return None
    prices = np.array([h.price_cents_per_kwh for h in window if h is not None])
    assert summary.slot_s is not None  # a whole day has one step length
    cadence = Cadence(summary.slot_s)  # the day's own cadence, not today's bundle's
    if home is None:
        return hindsight_cents(spec, prices[0], prices[1:], summary.first_charge_kwh, cadence)
    rule, net_before = home  # behind the meter: on every step's metered net load
    n_steps = (end_utc - start_utc) // cadence.step_s
    nets = net_before(end_utc, n_steps)
    if len(nets) < n_steps:
        return None  # a read is missing: the day is not judged
    first = summary.first_charge_kwh
    return home_hindsight_cents(spec, rule, prices[0], prices[1:], nets, first, cadence)


def build_report(
    ledger: Ledger, store: PriceStore, profile: Profile, since: date, until: date
) -> LedgerReport:
    """The report of Chicago days since..until (inclusive)."""
    report = LedgerReport()
    day = since
    while day <= until:
        start, end = local_day_bounds_utc(day)
        steps = ledger.booked_between(start, end)
        for hour in store.hourly_window(end, (end - start) // HOUR_S, end):
            if hour is not None:
                report.prices_cents_per_kwh[hour.hour_start_utc] = hour.price_cents_per_kwh
        if steps:
            report.steps.extend(steps)
            summary = ledger.period_summary(start, end)
            best = day_hindsight_cents(ledger, store, profile.battery, start, end, summary)
            report.days.append(_day_row(day, steps, summary, best))
        day += timedelta(days=1)
    return report


def _day_row(
    day: date,
    steps: list[tuple[Decision, float | None]],
    summary: PeriodSummary,
    hindsight: float | None,
) -> DayRow:
    rewards = [r for _, r in steps if r is not None]
    return DayRow(
        day,
        len(steps),
        dict(Counter(d.action.wire_name for d, _ in steps)),
        sum(rewards) / 100,
        summary.unsettled,
        None if hindsight is None else hindsight / 100,
        summary.stateless,
    )


def format_report(report: LedgerReport) -> str:
    """The days and months as a plain-text table."""
    lines = [
        f"{'day (Chicago)':<14}{'steps':>6}{'charge':>8}{'disch.':>8}{'idle':>6}"
        f"{'profit $':>10}{'perfect $':>11}{'% of perfect':>14}"
    ]
    for d in report.days:
        best = "" if d.hindsight_usd is None else f"{d.hindsight_usd:.2f}"
        pct = "" if not d.hindsight_usd else f"{100 * d.profit_usd / d.hindsight_usd:.1f}"
        notes = [f"{d.unsettled} not settled yet"] if d.unsettled else []
        notes += [f"{d.stateless} without a battery state"] if d.stateless else []
        note = f"  ({'; '.join(notes)})" if notes else ""
        lines.append(
            f"{d.day.isoformat():<14}{d.steps:>6}{d.actions.get('charge', 0):>8}"
            f"{d.actions.get('discharge', 0):>8}{d.actions.get('idle', 0):>6}"
            f"{d.profit_usd:>10.2f}{best:>11}{pct:>14}{note}"
        )
    for m in report.months():
        judged = "no whole day to judge"
        if m.judged_days and m.hindsight_usd:
            share = 100 * m.judged_profit_usd / m.hindsight_usd
            judged = (
                f"${m.judged_profit_usd:.2f} of perfect foresight's ${m.hindsight_usd:.2f} "
                f"({share:.1f} %) over {m.judged_days} whole day(s)"
            )
        lines.append(f"month {m.month}: profit ${m.profit_usd:.2f}; {judged}")
    return "\n".join(lines)
