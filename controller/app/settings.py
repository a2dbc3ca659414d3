"""The loop's own sections: `[guardrails]`, `[battery]`, `[schedule]` and `[prices]` (the
print timing the 5-minute cadence and the replay share, core/slots.SlotTiming); the app
reads them, settings.py assembles them (docs/ARCHITECTURE.md)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from controller.core.cadence import Cadence, parse_cadence
from controller.core.home import ARBITRAGE_RULE, HomeRule
from controller.setting_fields import Section

__all__ = [
    "MAX_BATTERY_STATE_AGE_S",
    "MAX_PRICE_AGE_S",
    "BatterySettings",
    "GuardrailSettings",
    "PriceSettings",
    "ScheduleSettings",
]

MAX_PRICE_AGE_S = 6 * 3600
MAX_BATTERY_STATE_AGE_S = 3600
"""Upper bounds of the guardrails' ages: beyond them a guardrail would be off in all but name."""


class GuardrailSettings(Section):
    """When to refuse to trade and idle instead."""

    max_price_age_s: float = Field(
        1800,
        gt=0,
        le=MAX_PRICE_AGE_S,
        description="newest 5-minute print older than this → idle (stale_prices); at most 6 h, "
        "so a large number cannot switch the guardrail off",
    )
    max_battery_state_age_s: float = Field(
        900,
        gt=0,
        le=MAX_BATTERY_STATE_AGE_S,
        description="battery state older than this → idle (stale_battery_state); at most an "
        "hour, in which the battery could have gone from empty to full",
    )
    max_battery_state_future_s: float = Field(
        120,
        ge=0,
        le=3600,
        description="battery state stamped further in the future than this (clock skew) is "
        "refused → idle (stale_battery_state)",
    )


class BatterySettings(Section):
    """The owner's backup reserve, and how far the battery's own report may differ from the
    profile the model was trained for."""

    reserve_percent: float = Field(
        0,
        ge=0,
        lt=100,
        description="backup reserve: never discharge below this share of the capacity (rounded "
        "up to 1/12 kWh); applied alike live and offline (core/profiles.with_reserve)",
    )

    export: Literal["full", "solar_only", "none"] | None = Field(
        None,
        description="what may leave the house (docs/HOME.md): full = battery and PV energy, "
        "solar_only = PV only (a Powerwall in self-powered mode), none = nothing; unset: the "
        "served bundle's (full for one trained with nothing behind the meter); a bundle "
        "trained for another rule is refused at start",
    )
    grid_charging: bool | None = Field(
        None,
        description="false: the battery charges from surplus PV only; unset: the served "
        "bundle's (true for one trained with nothing behind the meter)",
    )

    def home_rule(self, trained: HomeRule | None) -> HomeRule:
        """The owner's rules: what is set, else what the bundle was trained for."""
        default = trained or ARBITRAGE_RULE
        return HomeRule(
            self.export or default.export,
            default.grid_charging if self.grid_charging is None else self.grid_charging,
        )

    spec_tolerance_percent: float = Field(
        10,
        ge=0,
        le=50,
        description="a state whose capacity_kwh or max_energy_per_hour_kwh differs from the "
        "profile's by more than this is refused (a real gateway reports its own, slightly "
        "different capacity); the charge must lie in [0, the profile's capacity]",
    )


class ScheduleSettings(Section):
    """When the hourly decision runs (UTC cron; minutes after every hour)."""

    first_attempt_minute: int = Field(2, ge=0, le=30, description="first attempt, minutes past")
    retry_every_minutes: int = Field(2, ge=1, le=15, description="retry interval while incomplete")
    decide_by_minute: int = Field(
        14, ge=0, le=50, description="decide with the guardrail if prices are still incomplete"
    )
    misfire_grace_s: int = Field(
        900,
        ge=1,
        le=3600,
        description="run a late job if at most this late (at most an hour: later, its hour is "
        "over; a huge value would overflow the scheduler's date arithmetic)",
    )
    startup_wait_s: float = Field(
        30,
        ge=0,
        le=80,
        description="at start, wait this long for the broker and the retained battery state "
        "before the first tick (systemd's start timeout is 90 s)",
    )
    cadence: str | None = Field(
        None,
        description="decide each hour, or each step inside it: hour, 5min, 15min … (default: "
        "what the bundle's profile was trained for; set, it must be that, or the daemon "
        "refuses to start)",
    )
    decision_delay_s: int = Field(
        30,
        ge=0,
        lt=60,
        description="a cadence inside the hour: decide this long after each step starts (the "
        "cron fires at this second of every minute, so under 60; until then the battery holds "
        "the previous step's command, which the simulated battery does for up to 60 s past its "
        "validity)",
    )
    slot_decide_by_s: int = Field(
        150,
        ge=0,
        lt=300,
        description="a cadence inside the hour: a step still missing inputs this long after it "
        "starts idles with the guardrail",
    )

    def decide_by_s(self, cadence: Cadence) -> int:
        """How long into a step a missing input keeps it pending (then the guardrail idles):
        `decide_by_minute` for an hour, `slot_decide_by_s` for a step inside it."""
        if cadence.decides_inside_the_hour:
            return self.slot_decide_by_s
        return self.decide_by_minute * 60

    @field_validator("cadence")
    @classmethod
    def _known_cadence(cls, name: str | None) -> str | None:
        if name is not None:
            parse_cadence(name)  # a ValueError names what is valid
        return name

    @model_validator(mode="after")
    def _ordered(self) -> ScheduleSettings:
        if self.decide_by_minute < self.first_attempt_minute:
            raise ValueError("decide_by_minute must not be before first_attempt_minute")
        if self.slot_decide_by_s < self.decision_delay_s:
            raise ValueError("slot_decide_by_s must not be before decision_delay_s")
        return self


class PriceSettings(Section):
    """`[prices]`: what the controller assumes about any price source's prints."""

    publication_delay_s: int = Field(
        300,
        ge=0,
        le=3600,
        description="5min cadence: a print is assumed known this long after its interval ends "
        "(ComEd does not document it; 300 s never counts on a print that may be late; at most "
        "an hour); was comed.publication_delay_s, which is still read",
    )
