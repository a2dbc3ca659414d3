"""A recording stand-in for the Powerwall gateway library's calls, for the bridge's tests."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from controller.app.publisher import command_for
from controller.core.actions import Action
from controller.core.decision import Decision

HOUR = 1_717_218_000


@dataclass
class RecordingGateway:
    """pypowerwall.Powerwall's calls the bridge makes, recorded; answers as a gateway would."""

    tedapi_mode: str = "v1r"
    soe_percent: float | None = 60.0
    mode: str = "autonomous"
    reserve_percent: float = 20.0
    refuse: bool = False
    calls: list[tuple[str, Any]] = field(default_factory=list)

    def level(self, scale: bool = False) -> float | None:
        return self.soe_percent

    def get_mode(self, force: bool = False) -> Any:
        return self.mode

    def get_reserve(self, scale: bool = True, force: bool = False) -> float | None:
        return self.reserve_percent

    def set_operation(
        self, level: float | None = None, mode: str | None = None, jsonformat: bool = False
    ) -> Any:
        self.calls.append(("set_operation", (mode, level)))
        return None if self.refuse else {"real_mode": mode, "backup_reserve_percent": level}

    def dispatch_battery_power(self, power_watts: float, duration_seconds: int) -> Any:
        self.calls.append(("dispatch", (power_watts, duration_seconds)))
        return None if self.refuse else {"power_watts": power_watts}

    def resume_battery_operation(self) -> Any:
        self.calls.append(("resume", None))
        return {"ok": True}

    load_w: float | None = 1200.0
    solar_w: float = 0.0

    def poll(self, api: str = "", jsonformat: bool = False) -> Any:
        if api != "/api/meters/aggregates" or self.load_w is None:
            return None
        return {"load": {"instant_power": self.load_w}, "solar": {"instant_power": self.solar_w}}


def command_payload(
    action: str, decision_id: str = "d1", start: int = HOUR, slot_s: int = 3600
) -> bytes:
    decision = Decision(
        start, decision_id, Action.from_wire_name(action), "policy", "m", 6.0, (), None, start,
        slot_s=slot_s,
    )  # fmt: skip
    return command_for(decision, start + 60).to_json()
