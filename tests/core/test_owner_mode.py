"""The owner's mode rules (core/owner_mode.py): expiry, keys, the decision a step gets."""

from __future__ import annotations

import pytest

from controller.core.actions import Action
from controller.core.decision import Decision
from controller.core.owner_mode import OwnerMode, owner_decision

HOUR = 1_717_218_000


def _policy(action: Action = Action.DISCHARGE) -> Decision:
    return Decision(HOUR, "s:policy", action, "policy", "m", 6.0, (1.0,), None, HOUR + 60.0)


def test_a_forced_mode_expires_into_auto_with_a_new_key() -> None:
    mode = OwnerMode().changed_to("charge", HOUR + 1800, HOUR + 600)
    assert mode.revision == 1 and mode.in_force(HOUR + 1799) == "charge"
    assert mode.in_force(HOUR + 1800) == "auto"
    assert mode.key(HOUR + 1799) != mode.key(HOUR + 1800)
    assert "expired" in mode.describe(HOUR + 1800)
    assert OwnerMode().changed_to("auto", HOUR + 99, HOUR).until_utc is None


def test_keys_never_repeat_across_a_reset_revision() -> None:
    """A deleted mode file starts at revision 0 again: the time it was set keeps ids apart."""
    first = OwnerMode().changed_to("idle", None, HOUR)
    later = OwnerMode().changed_to("idle", None, HOUR + 7200)
    assert first.revision == later.revision and first.key(HOUR) != later.key(HOUR + 7200)


@pytest.mark.parametrize("mode_name", ["idle", "charge", "discharge"])
def test_a_forced_step_is_the_owners_action_with_its_own_id(mode_name: str) -> None:
    mode = OwnerMode().changed_to(mode_name, None, HOUR + 300)  # type: ignore[arg-type]
    decision = owner_decision("s", mode, HOUR, 3600, HOUR + 300, _policy())
    assert decision is not None
    assert decision.action is Action.from_wire_name(mode_name)
    assert decision.reason == "owner_override" and decision.decision_id != "s:policy"
    assert decision.valid_until_utc == HOUR + 3600 and "policy decided discharge" in decision.detail


def test_back_to_auto_mid_step_follows_the_policy_or_idles_until_it_decides() -> None:
    """Before the policy has decided, the forced command must not run on: idle, under a key
    of its own, so the policy's decision gets a decision of its own when it comes."""
    mode = OwnerMode().changed_to("charge", None, HOUR).changed_to("auto", None, HOUR + 120)
    waiting = owner_decision("s", mode, HOUR, 3600, HOUR + 120, None)
    assert waiting.action is Action.IDLE and "until the policy decides" in waiting.detail
    resumed = owner_decision("s", mode, HOUR, 3600, HOUR + 900, _policy(Action.DISCHARGE))
    assert resumed.action is Action.DISCHARGE and resumed.reason == "owner_override"
    assert resumed.decision_id != waiting.decision_id
