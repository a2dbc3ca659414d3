"""Guardrails: when the controller must not trust its inputs, it idles and says why.

Lessons from other controllers (FACTS.md): acting on missing, zero or stale prices and on an
unknown battery state caused harm. Reasons are stable strings used in commands, the ledger and
metrics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

REASON_POLICY = "policy"
REASON_STALE_PRICES = "stale_prices"
REASON_STALE_BATTERY_STATE = "stale_battery_state"
REASON_POLICY_ERROR = "policy_error"
REASON_STALE_DAY_AHEAD = "stale_day_ahead"
REASONS = (
    REASON_POLICY,
    REASON_STALE_PRICES,
    REASON_STALE_BATTERY_STATE,
    REASON_POLICY_ERROR,
    REASON_STALE_DAY_AHEAD,
)


@dataclass(frozen=True)
class GuardrailLimits:
    """Age limits in seconds."""

    max_price_age_s: float = 1800.0
    max_battery_state_age_s: float = 900.0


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
    if age_s > limits.max_battery_state_age_s:
        return GuardrailVerdict(
            REASON_STALE_BATTERY_STATE,
            f"battery state is {age_s:.0f} s old (limit {limits.max_battery_state_age_s:.0f} s)",
        )
    return GuardrailVerdict(None)
