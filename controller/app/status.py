"""The controller's status: what an owner's dashboard shows, in one retained message.

Published on `…/controller/status` after every tick when Home Assistant discovery is on
(`[homeassistant] discovery = true`); the discovery entities (adapters/homeassistant/) read their
values from it. Every value says what it is: the last *complete* hour's billed mean and the
current hour's running mean of the prints so far are separate fields with their own hours,
and a value that is not known is `null` (Home Assistant shows it as unknown), never the last
good one shown as fresh. Prices are USD/kWh and profits USD (mark to market, the ledger's
rewards) over the Chicago day and month, ComEd's billing calendar. `publish_status` puts it on
the MQTT session, retained.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from statistics import fmean
from typing import TYPE_CHECKING, Any

from controller.app.owner_override import OwnerOverride
from controller.core.day_ahead import chicago_day, local_day_bounds_utc
from controller.core.timestamps import HOUR_S, floor_hour, format_iso_utc
from controller.stores.day_ahead import DayAheadStore
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore

if TYPE_CHECKING:
    from controller.adapters.mqtt.session import MqttSession
    from controller.core.decision import Decision
    from controller.wire.messages import BatteryState

__all__ = ["StatusSources", "controller_status", "publish_status"]

STATUS_SCHEMA = 1


def _usd(cents: float | None) -> float | None:
    return None if cents is None else round(cents / 100, 6)


def _local_bounds_utc(now_utc: float) -> tuple[int, int]:
    """UTC starts of the Chicago day and month that contain `now_utc`."""
    day = chicago_day(int(now_utc))
    return local_day_bounds_utc(day)[0], local_day_bounds_utc(day.replace(day=1))[0]


@dataclass(frozen=True)
class StatusSources:
    """What the status reads: the stores, the owner's mode and two numbers of the served
    profile. The daemon builds it beside the loop, so the status never reads the loop."""

    prices: PriceStore
    day_ahead: DayAheadStore | None
    ledger: Ledger
    owner: OwnerOverride | None
    capacity_kwh: float
    max_battery_state_age_s: float
    home: bool = False
    """The served profile is behind the meter: the status adds the home's metered power and
    names the profit what it is there, the bill's savings (marked to market)."""


def _home_status(
    sources: StatusSources, state: BatteryState | None, fresh: bool, profit: dict[str, Any]
) -> dict[str, Any]:
    """The home's last metered interval (mean kW) and the savings, for a home profile."""
    if not sources.home:
        return {}
    last = (
        state.home_intervals[-1] if state is not None and fresh and state.home_intervals else None
    )
    return {
        "home_load_kw": None if last is None else round(last.load_kw, 3),
        "home_pv_kw": None if last is None else round(last.pv_kw, 3),
        "home_interval_end_utc": None
        if last is None
        else format_iso_utc(int(last.interval_end_utc.timestamp())),
        "savings_today_usd": profit["profit_today_usd"],
        "savings_month_usd": profit["profit_month_usd"],
    }


def controller_status(
    sources: StatusSources,
    decision: Decision | None,
    state: BatteryState | None,
    now_utc: float,
) -> dict[str, Any]:
    """The status after a tick: prices from the store, the step's decision, the battery."""
    hour_start = floor_hour(int(now_utc))
    (last_hour,) = sources.prices.hourly_window(hour_start, 1)  # ≥ min_prints: may gain one
    so_far = sources.prices.prints_between(hour_start, hour_start + HOUR_S)
    day_ahead = None
    if sources.day_ahead is not None:
        window = sources.day_ahead.window(hour_start, 1)
        day_ahead = float(window[0]) if window.size and window[0] == window[0] else None
    day_start, month_start = _local_bounds_utc(now_utc)
    until = int(now_utc) + 1  # the steps that have started
    capacity = sources.capacity_kwh
    fresh = (
        state is not None
        and now_utc - state.as_of_utc.timestamp() <= sources.max_battery_state_age_s
    )
    charge = state.charge_kwh if state is not None and fresh else None  # an old state: unknown
    profit = {
        "profit_today_usd": _usd(sources.ledger.reward_cents_between(day_start, until)),
        "profit_month_usd": _usd(sources.ledger.reward_cents_between(month_start, until)),
    }
    return {
        "schema": STATUS_SCHEMA,
        "as_of_utc": format_iso_utc(int(now_utc)),
        "price_last_hour_usd_per_kwh": _usd(last_hour.price_cents_per_kwh if last_hour else None),
        "price_last_hour_start_utc": format_iso_utc(hour_start - HOUR_S) if last_hour else None,
        "price_last_hour_prints": last_hour.n_intervals if last_hour else None,
        "price_hour_so_far_usd_per_kwh": _usd(
            fmean(p.price_cents_per_kwh for p in so_far) if so_far else None
        ),
        "price_hour_so_far_prints": len(so_far),
        "price_hour_start_utc": format_iso_utc(hour_start),
        "day_ahead_usd_per_kwh": _usd(day_ahead),
        "action": decision.action.wire_name if decision else None,
        "reason": decision.reason if decision else None,
        "decision_id": decision.decision_id if decision else None,
        "valid_until_utc": format_iso_utc(decision.valid_until_utc) if decision else None,
        "owner_mode": None if sources.owner is None else sources.owner.mode.describe(now_utc),
        "charge_kwh": None if charge is None else round(charge, 4),
        "charge_percent": None if charge is None else round(100 * charge / capacity, 1),
        "battery_as_of_utc": (
            format_iso_utc(int(state.as_of_utc.timestamp())) if state is not None else None
        ),
        **profit,
        "day_start_utc": format_iso_utc(day_start),
        "month_start_utc": format_iso_utc(month_start),
        **_home_status(sources, state, fresh, profit),
    }


def publish_status(session: MqttSession, status: dict[str, Any]) -> None:
    """The status on `…/controller/status`, retained, QoS 1 (what the discovery entities read;
    the next tick publishes afresh, so a publish paho refused is not retried)."""
    session.publish(session.topics.status, json.dumps(status))
