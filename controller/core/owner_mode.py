"""The owner's mode: `auto` (the policy decides), or `idle` / `charge` / `discharge` forced,
each with an optional expiry — and the decision it makes for a step.

An override is its own decision beside the policy's (docs/ARCHITECTURE.md, "The owner's
mode"): the policy still decides every step first-wins, and while a forced mode holds the
command published for the step is the owner's. Every mode change is a new `revision`; the
owner's decision for a step is keyed by the step and the mode's `key` at that moment, so a
change (or an expiry) mid-step is a new decision with a new `decision_id`, and a restart that
finds the same mode republishes the same one. When a forced mode ends mid-step (`auto`, or
its expiry), the rest of the step follows the policy's decision for it — as another owner
decision, because the battery already applied the policy's `decision_id` once and would
refuse it as a duplicate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from controller.core.actions import Action
from controller.core.decision import Decision
from controller.core.timestamps import format_iso_utc

__all__ = [
    "MAX_OVERRIDE_S",
    "MODE_NAMES",
    "OWNER_MODEL_ID",
    "REASON_OWNER_OVERRIDE",
    "ModeName",
    "OwnerMode",
    "decision_key",
    "owner_decision",
    "owner_decision_id",
]

ModeName = Literal["auto", "idle", "charge", "discharge"]
MODE_NAMES: tuple[ModeName, ...] = ("auto", "idle", "charge", "discharge")
REASON_OWNER_OVERRIDE = "owner_override"
OWNER_MODEL_ID = "owner"
MAX_OVERRIDE_S = 7 * 24 * 3600
"""The longest expiry a mode change may ask for: a forgotten `charge` must not hold for ever
by a typo in `until_utc` (no expiry at all is allowed, and says so in the status)."""


@dataclass(frozen=True)
class OwnerMode:
    """The mode the owner set last, when, until when (None: until changed), and its
    revision (one more per change; 0 is the never-set `auto`)."""

    mode: ModeName = "auto"
    until_utc: float | None = None
    set_at_utc: float = 0.0
    revision: int = 0

    def expired(self, now_utc: float) -> bool:
        """A forced mode whose expiry has passed (it is `auto` again)."""
        return self.until_utc is not None and now_utc >= self.until_utc

    def in_force(self, now_utc: float) -> ModeName:
        """The mode that holds at `now_utc`."""
        return "auto" if self.expired(now_utc) else self.mode

    def key(self, now_utc: float) -> str:
        """What an owner's decision for a step was made under: a new key, a new decision.
        The time it was set is in it too, so a deleted mode file (revision 0 again) never
        reuses an old decision's id."""
        expired = "-expired" if self.expired(now_utc) else ""
        return f"{self.revision}-{int(self.set_at_utc)}{expired}"

    def changed_to(self, mode: ModeName, until_utc: float | None, now_utc: float) -> OwnerMode:
        """The next revision: `mode` from `now_utc` on (an expiry only for a forced mode)."""
        until = None if mode == "auto" else until_utc
        return OwnerMode(mode, until, now_utc, self.revision + 1)

    def describe(self, now_utc: float) -> str:
        """`charge until 2026-12-15T18:00:00Z`, `idle`, `auto (charge expired …)`."""
        if self.expired(now_utc):
            assert self.until_utc is not None
            return f"auto ({self.mode} expired {format_iso_utc(int(self.until_utc))})"
        if self.until_utc is None:
            return self.mode
        return f"{self.mode} until {format_iso_utc(int(self.until_utc))}"


def forced_action(mode: ModeName) -> Action | None:
    """The action a forced mode commands; None for `auto`."""
    return None if mode == "auto" else Action.from_wire_name(mode)


def decision_key(mode: OwnerMode, now_utc: float, policy_decided: bool) -> str:
    """The key of the owner's decision for a step now: the mode's, and in `auto` before the
    policy has decided, a `-waiting` one (its idle gives way once the policy decides)."""
    waiting = mode.in_force(now_utc) == "auto" and not policy_decided
    return f"{mode.key(now_utc)}{'-waiting' if waiting else ''}"


def owner_decision_id(site_id: str, step_start_utc: int, key: str) -> str:
    """The owner's decision for a step under a mode key (see `OwnerMode.key`)."""
    return f"{site_id}:{format_iso_utc(step_start_utc)}:owner:{key}"


def owner_decision(
    site_id: str,
    mode: OwnerMode,
    step_start_utc: int,
    slot_s: int,
    now_utc: float,
    policy: Decision | None,
) -> Decision:
    """The owner's decision for the step at `now_utc` under `mode` (the caller asks only
    when a forced mode holds, or when the owner decided something in this step to take back).

    Back in `auto` mid-step the owner's decision carries the policy's action; if the policy
    has not decided the step yet, it is `idle` — what the battery does with no valid command —
    under a key of its own (`decision_key`), so the policy's decision, when it comes, gets
    one more owner's decision with its action instead of leaving the forced one running.
    """
    forced = forced_action(mode.in_force(now_utc))
    if forced is not None:
        action = forced
    elif policy is not None:
        action = policy.action
    else:
        action = Action.IDLE
    detail = f"owner's mode {mode.describe(now_utc)}"
    if forced is None and policy is None:
        detail += ": idle until the policy decides the step"
    elif forced is None:
        detail += f": the policy's {action.wire_name} for the rest of the step"
    elif policy is not None:
        detail += f" (the policy decided {policy.action.wire_name})"
    return Decision(
        hour_start_utc=step_start_utc,
        decision_id=owner_decision_id(
            site_id, step_start_utc, decision_key(mode, now_utc, policy is not None)
        ),
        action=action,
        reason=REASON_OWNER_OVERRIDE,
        model_id=OWNER_MODEL_ID,
        charge_kwh=None if policy is None else policy.charge_kwh,
        prices_cents_per_kwh=(),
        q_values=None,
        decided_at_utc=now_utc,
        detail=detail,
        slot_s=slot_s,
    )
