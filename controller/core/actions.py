"""The action table shared by env, policy, daemon and battery: `Discrete(3)`."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["ACTION_NAMES", "ACTION_TABLE", "Action"]


class Action(IntEnum):
    """What the battery does for one hour (the paper's action space, in its order)."""

    IDLE = 0
    CHARGE = 1
    DISCHARGE = 2

    @property
    def wire_name(self) -> str:
        """The lowercase name used in MQTT payloads and ledgers."""
        return self.name.lower()

    @classmethod
    def from_wire_name(cls, name: str) -> Action:
        """Parse `idle|charge|discharge`; anything else is a ValueError naming the choices."""
        try:
            return cls[name.upper()]
        except KeyError:
            raise ValueError(f"unknown action {name!r}; expected one of {ACTION_NAMES}") from None


ACTION_NAMES: tuple[str, ...] = tuple(a.wire_name for a in Action)
ACTION_TABLE: dict[int, str] = {int(a): a.wire_name for a in Action}
