"""What a battery would have saved on a home's ComEd bill: `rtp-battery savings`.

For a range of the owner's metered load (and PV) and ComEd's prices, the supply charge without a
battery and with it under each rule, per Chicago month, in $ and % of the most any rule could
save (perfect foresight with the energy left at the end worth nothing: the bill's own bound).
The rules are the causal planners behind the meter — the day-ahead planner on hourly prices, and
on 5-minute prints also `nowcast_mpc` (and `sdp_mpc` when given a deviation model fitted on
earlier prints) — all on the same exact home model (controller/core/home*:
the owner's export rule and grid charging, the meter billed at the hour's mean price). docs/HOME.md
says which charges of a ComEd bill this is and which it leaves out.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from controller.core.battery import BatterySpec
from controller.core.cadence import FIVE_MINUTES, HOURLY, Cadence
from controller.core.deviation_model import DeviationModel
from controller.core.home import HomeBattery, HomeRule
from controller.core.home_energy import NetLoad, require_reads_every
from controller.core.home_nowcast import HomeNowcastRule
from controller.core.home_planners import DayAheadHomePlanner, home_perfect_foresight
from controller.core.home_rollout import (
    HomeMarket,
    HomeRolloutResult,
    MonthRow,
    StepDecideFn,
    home_rollout,
    monthly,
)
from controller.core.home_sdp import HomeSdpRule
from controller.core.intra_hour import IntraHourMarket
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import Profile, get_profile
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.timestamps import HOUR_S, format_iso_utc
from controller.errors import HomeEnergyCoverageError
from simulator.training.home_table import home_policy_decide

__all__ = [
    "PERFECT",
    "SLOT_HISTORY_HOURS",
    "HomePolicy",
    "PolicySavings",
    "SavingsReport",
    "load_home_policy",
    "savings_report",
]

PERFECT = "perfect foresight"
HISTORY_DAYS = 7
"""Days of load before the range the planners' forecast may read (when the load file has them)."""
SLOT_HISTORY_HOURS = 48
"""Hours of prints before the first decided hour on 5-minute prints (what a slot view reads)."""


@dataclass
class PolicySavings:
    """One rule over the range."""

    name: str
    savings_usd: float
    pct_of_perfect: float
    months: list[MonthRow]
    seconds: float
    """Wall time of its rollout (the planners' solves included)."""


@dataclass
class SavingsReport:
    """Every rule on one home and one price series."""

    prices: str
    load: str
    rule: dict[str, object]
    battery: dict[str, float]
    cadence: str
    start_utc: str
    end_utc: str
    bill_without_usd: float
    net_load_kwh: float
    policies: list[PolicySavings] = field(default_factory=list)
    months: list[str] = field(default_factory=list)
    bill_without_by_month_usd: list[float] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The report as plain JSON types."""
        return asdict(self)


@dataclass(frozen=True)
class _Range:
    market: HomeMarket
    first_hour: int
    history_net_kwh: NDArray[np.float64]


@dataclass(frozen=True)
class HomePolicy:
    """A trained home bundle for the report: its name, its forward pass and its builder."""

    name: str
    forward: Callable[[NDArray[np.float32]], NDArray[np.float32]]
    builder: SlotObservationBuilder


def load_home_policy(bundle: Path, name: str) -> tuple[HomePolicy, Profile]:
    """A home bundle as a report's row (its builder with the bundle's deviation model, which
    an `sdp`-hinted one plans on), and the profile it was trained for."""
    from controller.model.bundle import read_manifest
    from controller.model.loader import Sb3DqnPolicy

    profile = get_profile(read_manifest(bundle).profile)
    if profile.home is None or profile.slot_observation is None:
        raise ValueError(
            f"{bundle} is a {profile.name} bundle, trained with nothing behind the meter; "
            "give a home bundle (models/da5-home for 5-minute prints, models/da-home for "
            "hourly prices)"
        )
    loaded = Sb3DqnPolicy.load(bundle, profile)
    builder = SlotObservationBuilder(
        profile.slot_observation,
        profile.battery,
        profile.cadence,
        loaded.deviation_model,
        home_rule=profile.home,
    )
    return HomePolicy(name, loaded.forward, builder), profile


def savings_report(
    prices: HourlyPriceSeries | IntraHourMarket,
    day_ahead: HourlyPriceSeries | None,
    load: NetLoad,
    rule: HomeRule,
    spec: BatterySpec,
    names: tuple[str, str] = ("", ""),
    progress: bool = True,
    policy: HomePolicy | None = None,
    deviation: DeviationModel | None = None,
) -> SavingsReport:
    """Bills without and with the battery under every rule the inputs allow (see the module
    docstring); `names` are the price and load files' names for the report; `policy` adds a
    trained home bundle's row (a 5-minute bundle on prints, the hourly `da-home` on hourly
    prices); `deviation` adds `sdp_mpc`'s (5-minute prints only; fit it on prints before the
    range). With a bundle every rule starts after the 48 hours its rows read."""
    cadence = FIVE_MINUTES if isinstance(prices, IntraHourMarket) else HOURLY
    battery = HomeBattery(spec, rule, cadence)
    prints = _policy_prints(prices, day_ahead, policy, cadence)
    history = SLOT_HISTORY_HOURS if prints is not None else 1
    span = _covered_range(prices, load, cadence, history)
    rules = _rules(battery, prices, day_ahead, span)
    if policy is not None and prints is not None:
        require_reads_every(load, cadence.step_s, policy.name)
        rules[policy.name] = lambda: home_policy_decide(
            policy.builder,
            policy.forward,
            prints,
            span.market,
            span.first_hour,
            span.history_net_kwh,
        )
    if deviation is not None:
        if not isinstance(prices, IntraHourMarket):
            raise ValueError("sdp_mpc decides 5-minute prints: give a 5-minute --prices")
        rules["sdp_mpc"] = lambda: HomeSdpRule(
            battery,
            prices,
            span.market,
            span.first_hour,
            deviation,
            history_net_kwh=span.history_net_kwh,
        )
    started = time.perf_counter()
    perfect = home_perfect_foresight(battery, span.market, bill_only=True)
    plan = perfect.actions
    results = {PERFECT: (_rollout(battery, span.market, lambda t, c: plan[t]), started)}
    bar = tqdm(rules.items(), desc="savings", unit="rule", disable=not progress, leave=False)
    for name, make in bar:
        bar.set_postfix_str(name)
        started_rule = time.perf_counter()
        results[name] = (_rollout(battery, span.market, make()), started_rule)
    return _report(results, span, rule, spec, cadence, names)


def _rollout(
    battery: HomeBattery, market: HomeMarket, decide: StepDecideFn
) -> tuple[HomeRolloutResult, float]:
    result = home_rollout(battery, market, decide)
    return result, time.perf_counter()


def _policy_prints(
    prices: HourlyPriceSeries | IntraHourMarket,
    day_ahead: HourlyPriceSeries | None,
    policy: HomePolicy | None,
    cadence: Cadence,
) -> IntraHourMarket | None:
    """The prints the rows of a slot view read: the 5-minute market, or — for the hourly home
    bundle on hourly prices — each hour's price as its twelve prints; None without a bundle on
    hourly prices (the planners need no history of prints)."""
    if policy is not None and policy.builder.cadence != cadence:
        raise ValueError(
            f"{policy.name} decides every {policy.builder.cadence.name}, the prices are "
            f"{'5-minute prints' if cadence == FIVE_MINUTES else 'hourly'}: give models/da5-home "
            "with 5-minute prints, models/da-home with hourly prices"
        )
    if isinstance(prices, IntraHourMarket):
        return prices
    if policy is None:
        return None
    if day_ahead is None:
        raise ValueError(f"{policy.name} plans on day-ahead prices: give --day-ahead FILE")
    return IntraHourMarket.from_hourly(prices, day_ahead)


def _covered_range(
    prices: HourlyPriceSeries | IntraHourMarket, load: NetLoad, cadence: Cadence, first: int
) -> _Range:
    """The hours both the prices and the load cover (the load's coverage found by asking it),
    from hour `first` of the prices (the hours before it are the rows' history)."""
    if isinstance(prices, IntraHourMarket):
        billed, start_utc = prices.billed_cents_per_kwh, prices.start_utc
    else:
        prices.require_no_gaps()
        billed, start_utc = prices.prices_cents_per_kwh, prices.start_utc
    hours = len(billed)
    load_start, load_end = load.span_utc
    first_hour = max(first, -(-(load_start - start_utc) // HOUR_S))
    last_hour = min(hours, (load_end - start_utc) // HOUR_S)
    if last_hour <= first_hour:
        raise HomeEnergyCoverageError(
            f"the load ({format_iso_utc(load_start)} … {format_iso_utc(load_end)}) covers none "
            f"of the prices' decided hours {format_iso_utc(start_utc + first * HOUR_S)} … "
            f"{format_iso_utc(start_utc + hours * HOUR_S)}; give load and prices for the same days"
        )
    market = HomeMarket.over_hours(billed, start_utc, load, cadence, first_hour, last_hour)
    return _Range(market, first_hour, _history(load, market, cadence))


def _history(load: NetLoad, market: HomeMarket, cadence: Cadence) -> NDArray[np.float64]:
    """The net load of up to `HISTORY_DAYS` days before the range, as far as the file has it."""
    for days in range(HISTORY_DAYS, 0, -1):
        steps = days * 24 * cadence.steps_per_hour
        try:
            return load.net_kwh(market.start_utc - steps * cadence.step_s, steps, cadence.step_s)
        except HomeEnergyCoverageError:
            continue
    return np.zeros(0)


def _rules(
    battery: HomeBattery,
    prices: HourlyPriceSeries | IntraHourMarket,
    day_ahead: HourlyPriceSeries | None,
    span: _Range,
) -> dict[str, Callable[[], StepDecideFn]]:
    """The causal rules these inputs allow, each made fresh (planners keep plans)."""
    rules: dict[str, Callable[[], StepDecideFn]] = {}
    if day_ahead is not None:
        rules["day-ahead planner"] = lambda: DayAheadHomePlanner(
            battery, span.market, day_ahead, span.history_net_kwh
        )
    if isinstance(prices, IntraHourMarket) and prices.day_ahead is not None:
        rules["nowcast_mpc"] = lambda: HomeNowcastRule(
            battery, prices, span.market, span.first_hour, history_net_kwh=span.history_net_kwh
        )
    return rules


def _report(
    results: dict[str, tuple[tuple[HomeRolloutResult, float], float]],
    span: _Range,
    rule: HomeRule,
    spec: BatterySpec,
    cadence: Cadence,
    names: tuple[str, str],
) -> SavingsReport:
    perfect = results[PERFECT][0][0]
    best = perfect.total_savings_usd
    market = span.market
    months = monthly(perfect)
    report = SavingsReport(
        prices=names[0],
        load=names[1],
        rule=rule.as_dict(),
        battery=spec.as_dict(),
        cadence=cadence.name,
        start_utc=format_iso_utc(market.start_utc),
        end_utc=format_iso_utc(market.step_start_utc(len(market))),
        bill_without_usd=float(perfect.idle_bill_cents.sum()) / 100,
        net_load_kwh=float(market.net_kwh.sum()),
        months=[m.month for m in months],
        bill_without_by_month_usd=[m.bill_without_usd for m in months],
    )
    for name, ((result, finished), started) in results.items():
        total = result.total_savings_usd
        report.policies.append(
            PolicySavings(
                name,
                total,
                100.0 * total / best if best > 0 else float("nan"),
                monthly(result),
                finished - started,
            )
        )
    return report
