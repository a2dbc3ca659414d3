"""A step's decision, as a value: what was decided, on what inputs, and why.

`decide_step` is pure and the one path of every cadence: guardrails, the step's own inputs,
then the policy; `decide` gives it the hourly window (slot_decision.py gives it the hour's
prints). The control loop does the I/O around it. The decision id is derived from site and
hour, so the same hour can never carry two different ids — a battery that has applied it will
refuse any second command for that hour.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.guardrails import (
    REASON_POLICY,
    REASON_POLICY_ERROR,
    REASON_STALE_DAY_AHEAD,
    REASON_STORAGE_ERROR,
    GuardrailLimits,
    check_inputs,
)
from controller.core.observation import ObservationBuilder
from controller.core.prints import PRINT_LIMIT_CENTS_PER_KWH
from controller.core.timestamps import HOUR_S, format_iso_utc

__all__ = [
    "Decision",
    "PolicyDecision",
    "PolicyFn",
    "Problem",
    "decide",
    "decide_step",
    "decision_id",
    "storage_error_decision",
]


@dataclass(frozen=True)
class PolicyDecision:
    """The chosen action and the Q-value of every action (for the ledger: "why?")."""

    action: Action
    q_values: tuple[float, ...]


# policy(observation) -> the greedy action and every action's Q-value
PolicyFn = Callable[[NDArray[np.float32]], PolicyDecision]


@dataclass(frozen=True)
class Decision:
    """One hour's decision, exactly as recorded in the ledger and published."""

    hour_start_utc: int
    decision_id: str
    action: Action
    reason: str
    model_id: str
    charge_kwh: float | None
    prices_cents_per_kwh: tuple[float | None, ...]
    q_values: tuple[float, ...] | None
    decided_at_utc: float
    detail: str = ""
    slot_s: int = HOUR_S
    """How long the decision holds: the step of its cadence (an hour, 5 or 15 minutes; then
    `hour_start_utc` is the step's start; the ledger keys every step by that start)."""

    @property
    def valid_until_utc(self) -> int:
        """End of the slot: a command is refused after this."""
        return self.hour_start_utc + self.slot_s


def decision_id(site_id: str, hour_start_utc: int) -> str:
    """Stable id for a site's hour."""
    return f"{site_id}:{format_iso_utc(hour_start_utc)}"


def storage_error_decision(decision: Decision, problem: str) -> Decision:
    """The idle that drives the step instead of `decision` when the ledger cannot record it
    (a full disk): an unrecorded decision must not move the battery, because after a restart
    the step could be decided differently. Its own id, so the battery applies it."""
    return replace(
        decision,
        decision_id=f"{decision.decision_id}:storage-error",
        action=Action.IDLE,
        reason=REASON_STORAGE_ERROR,
        q_values=None,
        detail=f"the ledger could not record {decision.reason} "
        f"{decision.action.wire_name} ({problem[:200]})",
    )


Problem = tuple[str, str]
"""(reason, detail) of an input that idles the step (core/guardrails.py's reasons)."""


def decide_step(
    *,
    site_id: str,
    step_start_utc: int,
    step_s: int,
    now_utc: float,
    window_cents_per_kwh: Sequence[float | None],
    newest_print_utc: float | None,
    charge_kwh: float | None,
    battery_as_of_utc: float | None,
    limits: GuardrailLimits,
    input_problem: Callable[[], Problem | None],
    build_row: Callable[[float], NDArray[np.float32]],
    policy: PolicyFn,
    model_id: str,
) -> Decision:
    """Every cadence's decision: the guardrails on the hourly window, the battery state and
    the clock; then what the step's own inputs lack (`input_problem`: a day-ahead price, fresh
    prints…); only then the policy, on the row `build_row(charge_kwh)` — each failure an idle
    with its reason. `decide` (the hourly window) and `slot_decision.decide_slot` (the hour's
    prints) say what their inputs are; the rest is this one path."""
    verdict = check_inputs(
        window_cents_per_kwh,
        newest_print_utc,
        None if charge_kwh is None else battery_as_of_utc,
        now_utc,
        limits,
    )

    def result(action: Action, reason: str, q: tuple[float, ...] | None, detail: str) -> Decision:
        return Decision(
            step_start_utc,
            decision_id(site_id, step_start_utc),
            action,
            reason,
            model_id,
            charge_kwh,
            tuple(window_cents_per_kwh),
            q,
            now_utc,
            detail,
            slot_s=step_s,
        )

    if verdict.reason is not None:
        return result(Action.IDLE, verdict.reason, None, verdict.detail)
    assert charge_kwh is not None
    lacking = input_problem()
    if lacking is not None:
        return result(Action.IDLE, lacking[0], None, lacking[1])
    answer, problem = ask_policy(lambda: build_row(charge_kwh), policy)
    if answer is None:
        return result(Action.IDLE, REASON_POLICY_ERROR, None, problem)
    return result(answer.action, REASON_POLICY, answer.q_values, "")


def decide(
    *,
    site_id: str,
    hour_start_utc: int,
    now_utc: float,
    window_cents_per_kwh: Sequence[float | None],
    newest_print_utc: float | None,
    charge_kwh: float | None,
    battery_as_of_utc: float | None,
    observation: ObservationBuilder,
    policy: PolicyFn,
    model_id: str,
    limits: GuardrailLimits,
    day_ahead_cents_per_kwh: NDArray[np.float64] | None = None,
) -> Decision:
    """The hourly cadence's decision (`decide_step` on the 48-hour window).

    A policy that observes day-ahead prices also needs the decided hour's day-ahead price
    (published the afternoon before); without it the decision is idle, `stale_day_ahead`.
    """
    prices = np.array([np.nan if p is None else p for p in window_cents_per_kwh])

    def lacking() -> Problem | None:
        if observation.lacks_decided_hour(day_ahead_cents_per_kwh):
            detail = "no day-ahead price for the decided hour; the day-ahead feed has not answered"
            return REASON_STALE_DAY_AHEAD, detail
        if float(np.abs(prices).max(initial=0.0)) > PRINT_LIMIT_CENTS_PER_KWH:  # a corrupt store
            return REASON_POLICY_ERROR, (
                f"absurd hourly price {float(np.abs(prices).max()):.3g} ¢/kWh in the window"
            )
        return None

    return decide_step(
        site_id=site_id,
        step_start_utc=hour_start_utc,
        step_s=HOUR_S,
        now_utc=now_utc,
        window_cents_per_kwh=window_cents_per_kwh,
        newest_print_utc=newest_print_utc,
        charge_kwh=charge_kwh,
        battery_as_of_utc=battery_as_of_utc,
        limits=limits,
        input_problem=lacking,
        build_row=lambda charge: observation.build(
            prices, charge, hour_start_utc, day_ahead_cents_per_kwh
        ),
        policy=policy,
        model_id=model_id,
    )


def ask_policy(
    build: Callable[[], NDArray[np.float32]], policy: PolicyFn
) -> tuple[PolicyDecision | None, str]:
    """Build the observation and ask the policy; (None, why not) when the observation or the
    Q-values are absurd or either step raises (a broken model must not stop the loop). Every
    cadence asks through here (`decide_step`)."""
    try:
        obs = build()
        problem = _absurd(obs, "observation")
        if problem:
            return None, problem
        answer = policy(obs)
    except Exception as error:
        return None, f"{type(error).__name__}: {error}"
    problem = _absurd(np.asarray(answer.q_values, dtype=np.float64), "Q-values")
    return (None, problem) if problem else (answer, "")


MAX_ABS_OBSERVATION = 1e4
"""No feature of any profile comes near this (raw prices are capped at 370 ¢/kWh, scaled ones
are O(1)); beyond it the input is corrupt and a network's answer meaningless."""
MAX_ABS_Q_VALUE = 1e9


def _absurd(values: NDArray[np.floating[Any]], what: str) -> str:
    """Why these numbers must not become a decision ("" if they may)."""
    limit = MAX_ABS_OBSERVATION if what == "observation" else MAX_ABS_Q_VALUE
    if not np.isfinite(values).all():
        return f"{what} not finite: {np.count_nonzero(~np.isfinite(values))} NaN/inf value(s)"
    if values.size and float(np.abs(values).max()) > limit:
        return f"{what} absurd: |value| {float(np.abs(values).max()):.3g} > {limit:g}"
    return ""
