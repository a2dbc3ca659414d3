"""The owner's mode as the loop applies it: which command a step gets while a forced mode
holds, and the mode's changes (docs/ARCHITECTURE.md, "The owner's mode").

The rules are pure (core/owner_mode.py); this keeps the mode (loaded from and saved to the
state directory), records the owner's decisions in the ledger beside the policy's and says
which one the step's command is. A change arrives on paho's thread, a tick runs on the
scheduler's: the mode is swapped whole under a lock, and each call reads it once.
"""

from __future__ import annotations

import logging
import threading
from datetime import UTC, datetime

from controller.core.decision import Decision
from controller.core.owner_mode import (
    MAX_OVERRIDE_S,
    OwnerMode,
    decision_key,
    owner_decision,
    owner_decision_id,
)
from controller.stores.ledger import Ledger
from controller.stores.owner_mode import OwnerModeFile
from controller.wire.messages import ModeRequest, ModeState

__all__ = ["OwnerOverride"]

log = logging.getLogger(__name__)


def _stamp(moment_utc: float | None) -> datetime | None:
    return None if moment_utc is None else datetime.fromtimestamp(moment_utc, UTC)


class OwnerOverride:
    """The owner's mode for one site and cadence (`step_s`: 3600 or 300)."""

    def __init__(self, site_id: str, ledger: Ledger, file: OwnerModeFile, step_s: int) -> None:
        self.site_id = site_id
        self.ledger = ledger
        self.file = file
        self.step_s = step_s
        self._lock = threading.Lock()
        self._mode = file.load()

    @property
    def mode(self) -> OwnerMode:
        """The mode as last set (see `OwnerMode.in_force` for what holds now)."""
        with self._lock:
            return self._mode

    def change(self, request: ModeRequest, now_utc: float) -> OwnerMode:
        """Apply a validated request: the next revision, saved before it takes effect.
        PayloadError for an expiry out of range (nothing changes then)."""
        until = request.expiry_utc(now_utc, MAX_OVERRIDE_S)
        with self._lock:
            new = self._mode.changed_to(request.mode, until, now_utc)
            self.file.save(new)
            self._mode = new
        log.info("owner's mode set: %s", new.describe(now_utc))
        return new

    def step_start(self, now_utc: float) -> int:
        """Start of the step (hour or slot) containing `now_utc`."""
        moment = int(now_utc)
        return moment - moment % self.step_s

    def wanted(
        self, step_start: int, now_utc: float, policy: Decision | None, *, create: bool = True
    ) -> Decision | None:
        """The owner's decision that is the step's command now, or None when the policy's
        is (core/owner_mode.py). `create` records a new one in the ledger."""
        mode = self.mode
        if not self._involved(mode, step_start, now_utc):
            return None  # auto, and nothing of the owner's in this step to take back
        return self._decision(mode, step_start, now_utc, policy, create)

    def due(
        self, now_utc: float, *, create: bool = True
    ) -> tuple[Decision | None, Decision | None]:
        """For the step at `now_utc`: the policy's decision and the owner's that is its
        command now — (None, None) without a look at the ledger's decisions when the owner
        has nothing to do with the step."""
        mode = self.mode
        step = self.step_start(now_utc)
        if not self._involved(mode, step, now_utc):
            return None, None
        policy = self.ledger.get(step)
        return policy, self._decision(mode, step, now_utc, policy, create)

    def pending(self, now_utc: float) -> bool:
        """Whether the step's owner's command is still to be published (a change, an expiry,
        or a new step under a forced mode)."""
        _, wanted = self.due(now_utc, create=False)
        return wanted is not None and not self.ledger.owner_is_published(wanted.decision_id)

    def _involved(self, mode: OwnerMode, step_start: int, now_utc: float) -> bool:
        """A forced mode holds, or the owner decided something in this step (a mode file
        deleted since does not make the ledger's owner's decisions go away)."""
        forced = mode.in_force(now_utc) != "auto"
        return forced or self.ledger.has_owner_decision(step_start)

    def _decision(
        self,
        mode: OwnerMode,
        step_start: int,
        now_utc: float,
        policy: Decision | None,
        create: bool,
    ) -> Decision:
        key = decision_key(mode, now_utc, policy is not None)
        stored = self.ledger.owner_decision(owner_decision_id(self.site_id, step_start, key))
        if stored is not None:
            return stored
        decision = owner_decision(self.site_id, mode, step_start, self.step_s, now_utc, policy)
        return self.ledger.record_owner(decision) if create else decision

    def state(self, now_utc: float) -> ModeState:
        """The retained `…/controller/mode` payload."""
        mode = self.mode
        return ModeState.model_validate(
            {
                "schema": 1,
                "mode": mode.in_force(now_utc),
                "set_mode": mode.mode,
                "until_utc": _stamp(mode.until_utc),
                "set_at_utc": _stamp(mode.set_at_utc if mode.revision else None),
                "revision": mode.revision,
                "description": mode.describe(now_utc),
            }
        )

    def next_expiry_utc(self, now_utc: float) -> float | None:
        """When the forced mode in force ends (None: it does not, or none holds)."""
        mode = self.mode
        return None if mode.in_force(now_utc) == "auto" else mode.until_utc
