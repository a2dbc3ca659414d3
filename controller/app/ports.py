"""Ports: the small interfaces the control loop needs from the outside world.

Only the wiring code (the registry, `daemon/`, the CLI) builds concrete adapters; tests pass
real adapters or, for faults a real part cannot produce on demand, small fakes.
"""

from __future__ import annotations

import threading
from datetime import date
from pathlib import Path
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from controller.core.decision import PolicyDecision
from controller.core.deviation_model import DeviationModel
from controller.core.owner_mode import OwnerMode
from controller.core.prices import HourlyPrice
from controller.core.prints import PricePoint
from controller.wire.messages import BatteryCommand, BatteryState

__all__ = [
    "BatteryLink",
    "BatteryStateSource",
    "CommandSink",
    "DayAheadSource",
    "MarketPrices",
    "Metrics",
    "Policy",
    "PriceArchive",
    "PriceSource",
]


class PriceSource(Protocol):
    """The utility's 5-minute prints (¢/kWh, oldest first): what is published by now.

    One tick's requests share a budget (`begin_tick`), and `abort` ends any wait at once
    (shutdown). ComEd is one implementation (adapters/comed/client.py); a second source is one
    more module and one entry in adapters/registry.py.
    """

    def latest_prints(self) -> list[PricePoint]:
        """The prints of about the last 24 h."""
        ...

    def prints_between(self, start_utc: int, end_utc: int) -> list[PricePoint]:
        """The prints stamped from `start_utc` to `end_utc`, both inclusive (a backfill)."""
        ...

    def begin_tick(self, budget_s: float | None) -> None:
        """Start a tick's shared request budget (None: no deadline)."""
        ...

    def abort(self) -> None:
        """Stop: end the request in flight and start no other."""
        ...


class DayAheadSource(Protocol):
    """Published day-ahead hourly prices of a local (America/Chicago) calendar day."""

    def day_ahead_prices(self, today_local: date, tomorrow: bool) -> list[HourlyPrice]:
        """Today's (or tomorrow's) prices; empty when not published yet."""
        ...


class MarketPrices(PriceSource, DayAheadSource, Protocol):
    """A price source that also publishes day-ahead prices (ComEd does both)."""


class CommandSink(Protocol):
    """Where battery commands go (MQTT in production)."""

    def publish_command(self, command: BatteryCommand) -> bool:
        """True once the command is handed to a connected broker session."""
        ...

    def publish_decision(self, record: dict[str, object]) -> None:
        """The full decision record, for people and dashboards."""
        ...


class BatteryStateSource(Protocol):
    """The battery's latest reported state."""

    def latest_state(self) -> BatteryState | None:
        """None until a valid state has been received."""
        ...


class BatteryLink(CommandSink, BatteryStateSource, Protocol):
    """The battery as the daemon drives it: commands out, its state in, and the start-up wait
    for a first state (the registry's `BATTERY_LINKS` build one by `battery_link`)."""

    def wait_ready(self, timeout_s: float, stop: threading.Event | None = None) -> bool:
        """True once the link is up and a first battery state has arrived (bounded)."""
        ...

    def connected(self) -> bool:
        """Whether the link to the battery is up now (for the start-up log)."""
        ...


class Policy(Protocol):
    """A trained policy: greedy action with Q-values."""

    model_id: str
    deviation_model: DeviationModel | None
    """The bundle's deviation model, which a `da5-sdp` observation's hint plans on."""

    def decide(self, observation: NDArray[np.float32]) -> PolicyDecision:
        """Action for one observation."""
        ...


class Metrics(Protocol):
    """What the loop reports; see adapters/prometheus/metrics.py for names and units."""

    def price_fetch_failed(self, kind: str) -> None:
        """A fetch failed with an error of this kind."""

    def prices_updated(
        self, hour_start_utc: int, price_cents_per_kwh: float, newest_print_utc: float | None
    ) -> None:
        """The latest complete hour and the newest print."""

    def newest_print(self, newest_print_utc: float | None) -> None:
        """The newest print (no complete hour yet)."""

    def battery_charge(self, charge_kwh: float | None, as_of_utc: float | None) -> None:
        """The battery state used for a decision."""

    def decision_made(self, action: str, reason: str, latency_s: float, at_utc: float) -> None:
        """A new decision."""

    def decision_counted(self, action: str, reason: str) -> None:
        """An owner's decision: counted, without a latency or a "last decision" time (those
        stay the policy's, so a forced mode never hides a policy that stopped deciding)."""

    def storage_failed(self, store: str) -> None:
        """Count a failed write to a store (controller/app/storage_guard.py)."""

    def command_published(self, ok: bool) -> None:
        """A publish attempt and whether it reached the broker."""

    def mark_to_market(self, pnl_cents: float | None) -> None:
        """The running P&L in cents (None: no step's reward is booked yet)."""

    def day_result(self, day_start_utc: int, pnl_cents: float, hindsight_cents: float) -> None:
        """The last complete Chicago day: its P&L and what perfect foresight would have earned."""

    def day_ahead_known(self, hours: int) -> None:
        """How many consecutive day-ahead hours the decision could see."""

    def home_power(self, load_kw: float, pv_kw: float, interval_end_utc: int) -> None:
        """Behind the meter: the home's last metered 5-minute read, as mean power."""

    def owner_mode_set(self, mode: OwnerMode, changed: bool) -> None:
        """The owner's mode now (`changed` False: loaded from the state dir at start-up)."""

    def owner_mode_refused(self, kind: str) -> None:
        """A mode request refused: `payload` (invalid) or `retained`."""


class ArchivedPrints(Protocol):
    """What a price archive wrote: the hourly file, and the 5-minute one when it had prints."""

    @property
    def hourly_path(self) -> Path:
        """The hourly means' CSV."""
        ...

    @property
    def hours(self) -> int:
        """Hours in it."""
        ...

    @property
    def five_minute_path(self) -> Path | None:
        """The 5-minute prints' CSV (None: the source had no prints for those days)."""
        ...

    @property
    def prints(self) -> int:
        """Prints written."""
        ...

    @property
    def missing_prints(self) -> int:
        """5-minute intervals written without a price."""
        ...


class PriceArchive(Protocol):
    """A price source's history as files, for `prices fetch` and `retrain` (ComEd's is
    adapters/comed/archive.ComedArchive; controller/registry.py picks it). Days are local
    (America/Chicago) and inclusive; `now_utc` None means the clock."""

    def prints_to_csv(
        self,
        start_day: str,
        end_day: str,
        out_dir: Path,
        *,
        cache_dir: Path | None = None,
        progress: bool = True,
        now_utc: float | None = None,
    ) -> ArchivedPrints:
        """The 5-minute prints and their hourly means."""
        ...

    def day_ahead_to_csv(
        self,
        start_day: str,
        end_day: str,
        out_dir: Path,
        *,
        cache_dir: Path | None = None,
        progress: bool = True,
        now_utc: float | None = None,
    ) -> Path:
        """The published day-ahead hourly prices of those days."""
        ...
