"""Guardrails: when the controller must not trust its inputs, it idles and says why.

Lessons from other controllers (docs/ARCHITECTURE.md): acting on missing, zero or stale prices and
on an unknown battery state caused harm. Reasons are stable strings used in commands, the ledger and
metrics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from controller.core.battery import BatterySpec

__all__ = [
    "GUARDRAIL_REASONS",
    "REASONS",
    "REASON_POLICY",
    "REASON_POLICY_ERROR",
    "REASON_STALE_DAY_AHEAD",
    "REASON_STALE_HOME_LOAD",
    "REASON_STALE_PRICES",
    "REASON_STORAGE_ERROR",
    "GuardrailLimits",
    "battery_state_problem",
    "check_inputs",
]

REASON_POLICY = "policy"
REASON_STALE_PRICES = "stale_prices"
REASON_STALE_BATTERY_STATE = "stale_battery_state"
REASON_POLICY_ERROR = "policy_error"
REASON_STALE_DAY_AHEAD = "stale_day_ahead"
REASON_STALE_HOME_LOAD = "stale_home_load"
"""A policy behind the meter lacks the home's metered load of the last hour (the battery has
not reported it): it would plan on load that is not there (controller/app/home_meter.py)."""
REASON_STORAGE_ERROR = "storage_error"
"""The ledger could not record the step's decision (a full disk): the battery idles, and the
idle is recorded once the ledger can be written again (controller/app/storage_guard.py)."""
REASONS = (
    REASON_POLICY,
    REASON_STALE_PRICES,
    REASON_STALE_BATTERY_STATE,
    REASON_POLICY_ERROR,
    REASON_STALE_DAY_AHEAD,
    REASON_STALE_HOME_LOAD,
    REASON_STORAGE_ERROR,
)
GUARDRAIL_REASONS = frozenset(
    {
        REASON_STALE_PRICES,
        REASON_STALE_BATTERY_STATE,
        REASON_STALE_DAY_AHEAD,
        REASON_STALE_HOME_LOAD,
    }
)
"""Reasons that depend on inputs which may still arrive within the hour (retried until the
decide-by minute); `policy_error` does not: a broken model stays broken."""


@dataclass(frozen=True)
class GuardrailLimits:
    """Age limits in seconds; a battery state stamped further ahead than the skew is refused."""

    max_price_age_s: float = 1800.0
    max_battery_state_age_s: float = 900.0
    max_battery_state_future_s: float = 120.0


def battery_state_problem(
    charge_kwh: float,
    capacity_kwh: float,
    max_energy_per_hour_kwh: float,
    spec: BatterySpec,
    tolerance_fraction: float,
    future_s: float | None,
    max_future_s: float,
) -> str | None:
    """Why a reported battery state cannot be trusted for this profile (None: it can).

    The policy was trained for `spec`; the check uses the *profile's* capacity, never the
    payload's own, so a state cannot make the policy decide on a charge its battery cannot hold.
    A real gateway reports its own, slightly different capacity and power: those may differ
    from the profile's by `tolerance_fraction`. `future_s` (how far `as_of_utc` lies ahead of
    the receiver's clock, when it has one) beyond `max_future_s` is a spoofed or broken clock.
    """
    if future_s is not None and future_s > max_future_s:
        return f"as_of_utc is {future_s:.0f} s in the future (limit {max_future_s:.0f} s)"
    values = (charge_kwh, capacity_kwh, max_energy_per_hour_kwh)
    if not all(math.isfinite(v) for v in values):
        return f"non-finite value in {values}"
    if not 0.0 <= charge_kwh <= spec.capacity_kwh:
        return f"charge_kwh {charge_kwh} is outside [0, {spec.capacity_kwh}] (the profile's)"
    for name, reported, expected in (
        ("capacity_kwh", capacity_kwh, spec.capacity_kwh),
        ("max_energy_per_hour_kwh", max_energy_per_hour_kwh, spec.max_energy_per_hour_kwh),
    ):
        if abs(reported - expected) > tolerance_fraction * expected:
            return (
                f"{name} {reported} differs from the profile's {expected} by more than "
                f"{100 * tolerance_fraction:g} %"
            )
    return None


@dataclass(frozen=True)
class GuardrailVerdict:
    """`reason` is None when the policy may decide; `detail` explains a refusal."""

    reason: str | None
    detail: str = ""


def check_inputs(
    window_cents_per_kwh: Sequence[float | None],
    newest_print_utc: float | None,
    battery_as_of_utc: float | None,
    now_utc: float,
    limits: GuardrailLimits,
) -> GuardrailVerdict:
    """Prices first (a complete, fresh window), then the battery state's age."""
    missing = [i for i, p in enumerate(window_cents_per_kwh) if p is None or not math.isfinite(p)]
    if missing:
        lags = sorted(len(window_cents_per_kwh) - i for i in missing)
        return GuardrailVerdict(
            REASON_STALE_PRICES,
            f"{len(missing)} of "
            f"{len(window_cents_per_kwh)} hourly prices missing "
            f"(hours ago: {lags[:6]}{'…' if len(lags) > 6 else ''})",
        )
    if newest_print_utc is None or now_utc - newest_print_utc > limits.max_price_age_s:
        age = "none" if newest_print_utc is None else f"{now_utc - newest_print_utc:.0f} s old"
        return GuardrailVerdict(
            REASON_STALE_PRICES,
            f"newest 5-minute price is {age} (limit {limits.max_price_age_s:.0f} s)",
        )
    if battery_as_of_utc is None:
        return GuardrailVerdict(REASON_STALE_BATTERY_STATE, "no battery state received")
    age_s = now_utc - battery_as_of_utc
    if -age_s > limits.max_battery_state_future_s:
        return GuardrailVerdict(
            REASON_STALE_BATTERY_STATE,
            f"battery state is stamped {-age_s:.0f} s in the future (limit "
            f"{limits.max_battery_state_future_s:.0f} s): check the battery's clock",
        )
    if age_s > limits.max_battery_state_age_s:
        return GuardrailVerdict(
            REASON_STALE_BATTERY_STATE,
            f"battery state is {age_s:.0f} s old (limit {limits.max_battery_state_age_s:.0f} s)",
        )
    return GuardrailVerdict(None)
