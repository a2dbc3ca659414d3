"""One 5-minute slot's decision: the hourly guardrails per slot, then the `da5-v1` policy.

The core half of the daemon's `5min` cadence (`controller/app/slot_loop.py` is the other). Mirrors
`decision.decide`: the same guardrail reasons and policy checks, with the slot's own
`decision_id` (its start) and `slot_s` = 300, so the command is valid until the slot ends. A
slot's prints are stale when the two newest prints the timing model says are known are both
missing (`SlotView.prints_stale`, which the offline rollout applies too).
"""

from __future__ import annotations

import numpy as np

from controller.core.actions import Action
from controller.core.cadence import FIVE_MINUTES, PRINT_S, Cadence
from controller.core.decision import (
    Decision,
    PolicyFn,
    ask_policy,
    decision_id,
)
from controller.core.guardrails import (
    REASON_POLICY,
    REASON_POLICY_ERROR,
    REASON_STALE_DAY_AHEAD,
    REASON_STALE_PRICES,
    GuardrailLimits,
    check_inputs,
)
from controller.core.intra_hour import SlotView
from controller.core.slot_observation import N_HOURLY, SlotObservationBuilder
from controller.core.slots import SlotTiming
from controller.core.timestamps import format_iso_utc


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
) -> Decision:
    """Guardrails first; the policy sees only a complete window, fresh prints, a known charge."""
    slot_start = view.market.hour_start_utc(view.hour) + view.slot * PRINT_S
    history = view.hourly_history(N_HOURLY)
    window = [float(p) if np.isfinite(p) else None for p in history]

    def result(action: Action, reason: str, q: tuple[float, ...] | None, detail: str) -> Decision:
        return Decision(
            slot_start,
            decision_id(site_id, slot_start),
            action,
            reason,
            model_id,
            charge_kwh,
            tuple(window),
            q,
            now_utc,
            detail,
            slot_s=cadence.step_s,
        )

    verdict = check_inputs(
        window, newest_print_utc, None if charge_kwh is None else battery_as_of_utc, now_utc, limits
    )
    if verdict.reason is not None:
        return result(Action.IDLE, verdict.reason, None, verdict.detail)
    if view.prints_stale():
        due = format_iso_utc(timing.known_through_end_utc(slot_start))
        return result(
            Action.IDLE,
            REASON_STALE_PRICES,
            None,
            f"neither the print of the interval ending {due} nor the one before has arrived",
        )
    assert charge_kwh is not None
    day_ahead = view.market.day_ahead_at(view.hour, 1)
    if day_ahead is None or not np.isfinite(day_ahead[0]):
        return result(Action.IDLE, REASON_STALE_DAY_AHEAD, None, "no day-ahead price for the hour")
    answer, problem = ask_policy(
        lambda: builder.build_levels(view, np.array([charge_kwh]))[0], policy
    )
    if answer is None:
        return result(Action.IDLE, REASON_POLICY_ERROR, None, problem)
    return result(answer.action, REASON_POLICY, answer.q_values, "")
