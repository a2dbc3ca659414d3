"""The pure decision: guardrails first, the policy only on complete, fresh inputs."""

from __future__ import annotations

import numpy as np
import pytest

from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY
from controller.core.decision import PolicyDecision, decide, decision_id
from controller.core.guardrails import GuardrailLimits
from controller.core.observation import PAPER_OBSERVATION, ObservationBuilder

HOUR = 1_748_797_200  # 2025-06-01T17:00:00Z
NOW = HOUR + 120
WINDOW = [2.0 + i / 100 for i in range(48)]


def _decide(window=WINDOW, newest=NOW - 120, charge=5.0, as_of=NOW - 60, policy=None):  # type: ignore[no-untyped-def]
    seen: list[np.ndarray] = []

    def charge_policy(obs: np.ndarray) -> PolicyDecision:
        seen.append(obs)
        return PolicyDecision(Action.CHARGE, (0.0, 1.0, -1.0))

    decision = decide(
        site_id="home",
        hour_start_utc=HOUR,
        now_utc=NOW,
        window_cents_per_kwh=window,
        newest_print_utc=newest,
        charge_kwh=charge,
        battery_as_of_utc=as_of,
        observation=ObservationBuilder(PAPER_OBSERVATION, PAPER_BATTERY),
        policy=policy or charge_policy,
        model_id="m@1",
        limits=GuardrailLimits(),
    )
    return decision, seen


def test_complete_fresh_inputs_reach_the_policy() -> None:
    decision, seen = _decide()
    assert (decision.action, decision.reason, decision.q_values) == (
        Action.CHARGE,
        "policy",
        (0.0, 1.0, -1.0),
    )
    assert len(seen) == 1 and seen[0][-1] == 5.0 and list(seen[0][:48]) == pytest.approx(WINDOW)
    assert decision.decision_id == decision_id("home", HOUR) == "home:2025-06-01T17:00:00Z"
    assert decision.valid_until_utc == HOUR + 3600


@pytest.mark.parametrize(
    "kwargs,reason,detail",
    [
        ({"window": [*WINDOW[:-1], None]}, "stale_prices", "1 of 48 hourly prices missing"),
        ({"newest": NOW - 3600}, "stale_prices", "3600 s old"),
        ({"newest": None}, "stale_prices", "none"),
        ({"charge": None}, "stale_battery_state", "no battery state"),
        ({"as_of": NOW - 1000}, "stale_battery_state", "1000 s old"),
    ],
)
def test_guardrails_idle_with_a_reason_and_never_ask_the_policy(kwargs, reason, detail) -> None:  # type: ignore[no-untyped-def]
    decision, seen = _decide(**kwargs)
    assert (decision.action, decision.reason) == (Action.IDLE, reason)
    assert detail in decision.detail and seen == [] and decision.q_values is None


def test_a_failing_policy_idles_with_policy_error() -> None:
    def broken(obs: np.ndarray) -> PolicyDecision:
        raise RuntimeError("torch exploded")

    decision, _ = _decide(policy=broken)
    assert (decision.action, decision.reason) == (Action.IDLE, "policy_error")
    assert "torch exploded" in decision.detail


@pytest.mark.parametrize(
    "q_values", [(float("nan"), 1.0, 0.0), (float("inf"), 0.0, 0.0), (1e300, 0.0, 0.0)]
)
def test_non_finite_or_absurd_q_values_idle_with_policy_error(q_values) -> None:  # type: ignore[no-untyped-def]
    decision, _ = _decide(policy=lambda obs: PolicyDecision(Action.CHARGE, q_values))
    assert (decision.action, decision.reason) == (Action.IDLE, "policy_error")
    assert "Q-values" in decision.detail


def test_an_absurd_price_in_the_window_idles_with_policy_error_before_the_policy() -> None:
    window = [*WINDOW[:-1], 1e307]  # what a 1e308 print averages to in the store
    decision, seen = _decide(window=window)
    assert (decision.action, decision.reason) == (Action.IDLE, "policy_error") and not seen
    assert "absurd hourly price" in decision.detail


def test_a_battery_state_stamped_in_the_future_is_not_fresh() -> None:
    decision, seen = _decide(as_of=NOW + 3600 * 24 * 365 * 70)  # 2099
    assert (decision.reason, seen) == ("stale_battery_state", [])
    assert "in the future" in decision.detail
