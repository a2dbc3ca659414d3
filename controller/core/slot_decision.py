"""A step inside the hour's decision: `decision.decide_step` on the hour's prints.

The core half of the loop's `HourPrints` inputs (controller/app/steps.py). The same guardrail
reasons and policy checks as every cadence, with the step's own `decision_id` (its start) and
`slot_s` (the cadence's step), so the command is valid until the step ends. A step's prints
are stale when the two newest prints the timing model says are known are both missing
(`SlotView.prints_stale`, which the offline rollout applies too).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from controller.core.cadence import FIVE_MINUTES, PRINT_S, Cadence
from controller.core.decision import Decision, PolicyFn, Problem, decide_step
from controller.core.guardrails import (
    REASON_STALE_DAY_AHEAD,
    REASON_STALE_HOME_LOAD,
    REASON_STALE_PRICES,
    GuardrailLimits,
)
from controller.core.intra_hour import SlotView
from controller.core.slot_observation import HOME_STEPS, N_HOURLY, SlotObservationBuilder
from controller.core.slots import SlotTiming
from controller.core.timestamps import format_iso_utc

__all__ = ["decide_slot"]


def decide_slot(
    *,
    site_id: str,
    view: SlotView,
    now_utc: float,
    newest_print_utc: float | None,
    charge_kwh: float | None,
    battery_as_of_utc: float | None,
    builder: SlotObservationBuilder,
    policy: PolicyFn,
    model_id: str,
    limits: GuardrailLimits,
    timing: SlotTiming,
    cadence: Cadence = FIVE_MINUTES,
    known_net_kwh: NDArray[np.float64] | None = None,
) -> Decision:
    """Guardrails first; the policy sees only a complete window, fresh prints, a known charge
    (and behind the meter the home's metered net load of the last hour, `known_net_kwh`: the
    steps before this one, oldest first)."""
    slot_start = view.market.hour_start_utc(view.hour) + view.slot * PRINT_S
    history = view.hourly_history(N_HOURLY)
    window = [float(p) if np.isfinite(p) else None for p in history]

    def lacking() -> Problem | None:
        if view.prints_stale():
            due = format_iso_utc(timing.known_through_end_utc(slot_start))
            detail = (
                f"neither the print of the interval ending {due} nor the one before has arrived"
            )
            return REASON_STALE_PRICES, detail
        day_ahead = view.market.day_ahead_at(view.hour, 1)
        if day_ahead is None or not np.isfinite(day_ahead[0]):
            return REASON_STALE_DAY_AHEAD, "no day-ahead price for the hour"
        known = 0 if known_net_kwh is None else len(known_net_kwh)
        if builder.spec.home and known < HOME_STEPS:
            detail = f"the home's metered load of {known} of the last {HOME_STEPS} steps is known"
            return REASON_STALE_HOME_LOAD, detail
        return None

    return decide_step(
        site_id=site_id,
        step_start_utc=slot_start,
        step_s=cadence.step_s,
        now_utc=now_utc,
        window_cents_per_kwh=window,
        newest_print_utc=newest_print_utc,
        charge_kwh=charge_kwh,
        battery_as_of_utc=battery_as_of_utc,
        limits=limits,
        input_problem=lacking,
        build_row=lambda charge: builder.build_levels(view, np.array([charge]), known_net_kwh)[0],
        policy=policy,
        model_id=model_id,
    )
