"""Prometheus metrics on their own registry (never the global one).

Units are in the names: `_seconds`, `_timestamp_seconds`, `_total`, and the two units a home
user reads, `_kwh` and `_cents_per_kwh` / `_cents`. Ages are computed at scrape time from the
injected clock, so a stale feed shows as old, never as fresh. A gauge whose value is not known
yet (no price, no decision, nothing booked) reads NaN, never a 0 that looks like a real price,
a 1970 timestamp or an even P&L. Every name passes `promtool check metrics` (no `hours` in a
name: its base unit would be seconds; tests/integration/test_promtool.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, Info, start_http_server

from controller.core.actions import ACTION_NAMES
from controller.core.guardrails import REASONS
from controller.core.owner_mode import MODE_NAMES, REASON_OWNER_OVERRIDE, OwnerMode
from controller.errors import PortBindError

__all__ = ["PREFIX", "ControllerMetrics", "serve_registry"]

PREFIX = "rtp_battery"


def serve_registry(registry: CollectorRegistry, what: str, host: str, port: int) -> tuple[Any, int]:
    """Serve `registry` on host:port (port 0 = free port); returns (server, port). A port in
    use or out of range is a `PortBindError` naming `what`: one clear line, no traceback."""
    try:
        server, _thread = start_http_server(port, addr=host, registry=registry)
    except (OSError, OverflowError) as error:
        raise PortBindError.from_os_error(what, host, port, error) from None
    return server, int(server.server_port)


class ControllerMetrics:
    """Every controller metric; implements the `Metrics` port."""

    def __init__(
        self,
        clock: Callable[[], float],
        registry: CollectorRegistry | None = None,
        day_ahead: bool = True,
    ) -> None:
        self.registry = registry or CollectorRegistry()
        self._clock = clock
        self._newest_print_utc = math.nan
        self._battery_as_of_utc = math.nan
        self._price_metrics(self.registry, day_ahead)
        self._battery_metrics(self.registry)
        self._decision_metrics(self.registry)
        self._owner_metrics(self.registry)
        self._process_metrics(self.registry)

    def _price_metrics(self, r: CollectorRegistry, day_ahead: bool) -> None:
        """Prices: the latest hour, the newest print's age, fetch failures, dropped prints."""
        self.price = Gauge(
            f"{PREFIX}_price_cents_per_kwh",
            "Latest complete hourly price (NaN before the first)",
            registry=r,
        )
        self.price.set(math.nan)
        self.price_hour = Gauge(
            f"{PREFIX}_price_hour_start_timestamp_seconds",
            "UTC start of the hour the latest price belongs to (NaN before the first)",
            registry=r,
        )
        self.price_hour.set(math.nan)
        self.price_age = Gauge(
            f"{PREFIX}_price_data_age_seconds",
            "Age of the newest 5-minute print (NaN before the first)",
            registry=r,
        )
        self.price_age.set_function(lambda: self._clock() - self._newest_print_utc)
        # only for profiles that observe day-ahead prices: a 0 elsewhere would read as an outage
        self.day_ahead_hours = (
            Gauge(
                f"{PREFIX}_day_ahead_prices_known",
                "Consecutive published day-ahead hourly prices from the decided hour on "
                "(NaN before the first decision)",
                registry=r,
            )
            if day_ahead
            else None
        )
        if self.day_ahead_hours is not None:
            self.day_ahead_hours.set(math.nan)
        self.prints_dropped = Counter(
            f"{PREFIX}_price_prints_dropped",
            "5-minute prints dropped as implausible (non-finite or beyond ±1000 ¢/kWh), once each",
            registry=r,
        )
        self.fetch_failures = Counter(
            f"{PREFIX}_price_fetch_failures", "Failed price fetches", ["kind"], registry=r
        )
        for kind in ("unavailable", "malformed", "empty", "error"):
            self.fetch_failures.labels(kind)

    def _battery_metrics(self, r: CollectorRegistry) -> None:
        """The battery as last reported: charge, state age, rejected states."""
        self.charge = Gauge(
            f"{PREFIX}_battery_charge_kwh", "Battery charge last reported", registry=r
        )
        self.charge.set(math.nan)
        self.battery_age = Gauge(
            f"{PREFIX}_battery_state_age_seconds",
            "Age of the battery state (NaN before the first)",
            registry=r,
        )
        self.battery_age.set_function(lambda: self._clock() - self._battery_as_of_utc)
        self.bad_state = Counter(
            f"{PREFIX}_battery_state_rejected", "Battery state payloads rejected", registry=r
        )

    def _decision_metrics(self, r: CollectorRegistry) -> None:
        """Decisions by action and reason, their latency and publication."""
        self.decisions = Counter(
            f"{PREFIX}_decisions",
            "Decisions (one per step: hour or 5-minute slot)",
            ["action", "reason"],
            registry=r,
        )
        for action in ACTION_NAMES:
            for reason in (*REASONS, REASON_OWNER_OVERRIDE):
                self.decisions.labels(action, reason)
        self.latency = Histogram(
            f"{PREFIX}_decision_latency_seconds",
            "Time to make and publish a decision",
            registry=r,
            buckets=(0.01, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30, 60),
        )
        self.last_decision = Gauge(
            f"{PREFIX}_last_decision_timestamp_seconds",
            "When the last decision was made (NaN before the first)",
            registry=r,
        )
        self.last_decision.set(math.nan)
        self.published = Counter(
            f"{PREFIX}_commands_published", "Commands handed to the broker", ["result"], registry=r
        )
        for result in ("ok", "failed"):  # served from the start, as a dashboard expects
            self.published.labels(result)

    def _owner_metrics(self, r: CollectorRegistry) -> None:
        """The owner's mode (core/owner_mode.py), as in force at scrape time (an expired mode
        reads `auto` at once), its changes and the requests refused."""
        self._owner_mode = OwnerMode()
        self.owner_mode = Gauge(
            f"{PREFIX}_owner_mode", "1 for the owner's mode in force", ["mode"], registry=r
        )
        for name in MODE_NAMES:
            self.owner_mode.labels(name).set_function(partial(self._owner_in_force, name))
        self.owner_mode_until = Gauge(
            f"{PREFIX}_owner_mode_until_timestamp_seconds",
            "When the owner's forced mode expires (NaN: no expiry, or auto)",
            registry=r,
        )
        self.owner_mode_until.set_function(self._owner_until)
        self.owner_mode_changes = Counter(
            f"{PREFIX}_owner_mode_changes", "Owner's mode changes applied", registry=r
        )
        self.owner_mode_rejected = Counter(
            f"{PREFIX}_owner_mode_rejected",
            "Owner's mode requests refused (bad payload, retained request)",
            ["kind"],
            registry=r,
        )
        for kind in ("payload", "retained"):
            self.owner_mode_rejected.labels(kind)

    def _owner_in_force(self, name: str) -> float:
        return float(self._owner_mode.in_force(self._clock()) == name)

    def _owner_until(self) -> float:
        mode = self._owner_mode
        if mode.until_utc is None or mode.in_force(self._clock()) == "auto":
            return math.nan
        return mode.until_utc

    def owner_mode_set(self, mode: OwnerMode, changed: bool) -> None:
        """The owner's mode now (at start-up, `changed` False: loaded from the state dir)."""
        self._owner_mode = mode
        if changed:
            self.owner_mode_changes.inc()

    def owner_mode_refused(self, kind: str) -> None:
        """A mode request refused: `payload` (invalid) or `retained` (see app/owner_view.py)."""
        self.owner_mode_rejected.labels(kind).inc()

    def _process_metrics(self, r: CollectorRegistry) -> None:
        """The daemon itself: MQTT, the scheduler, the model and its reloads, the P&L."""
        self.mqtt_connected = Gauge(
            f"{PREFIX}_mqtt_connected", "1 while connected to the broker", registry=r
        )
        self.scheduler_errors = Counter(
            f"{PREFIX}_scheduler_errors", "Scheduled ticks that raised", registry=r
        )
        self.scheduler_misfires = Counter(
            f"{PREFIX}_scheduler_misfires", "Scheduled ticks skipped as too late", registry=r
        )
        self.messages_dropped = Counter(
            f"{PREFIX}_mqtt_messages_dropped",
            "MQTT messages whose handling raised and that were dropped (topic role, error type)",
            ["topic", "error"],
            registry=r,
        )
        self.storage_failures = Counter(
            f"{PREFIX}_storage_failures",
            "Writes to the state dir that failed (store: ledger, prices, day_ahead)",
            ["store"],
            registry=r,
        )
        self.model = Info(f"{PREFIX}_model", "The policy in use", registry=r)
        self.pnl = Gauge(
            f"{PREFIX}_mark_to_market_pnl_cents",
            "Sum of the booked step rewards (cash + stored energy at the latest price; "
            "NaN before the first is booked)",
            registry=r,
        )
        self.pnl.set(math.nan)
        self.day_pnl = Gauge(
            f"{PREFIX}_day_pnl_cents",
            "Mark-to-market P&L of the last complete Chicago day (NaN before the first)",
            registry=r,
        )
        self.day_pnl.set(math.nan)
        self._home_metrics(r)
        self.day_hindsight = Gauge(
            f"{PREFIX}_day_perfect_foresight_cents",
            "What perfect foresight would have earned that day from its starting charge",
            registry=r,
        )
        self.day_hindsight.set(math.nan)
        self.day_start = Gauge(
            f"{PREFIX}_day_start_timestamp_seconds",
            "UTC start of the Chicago day the two day gauges describe (NaN before the first)",
            registry=r,
        )
        self.day_start.set(math.nan)
        self.reloads = Counter(
            f"{PREFIX}_model_reloads", "SIGHUP model reloads by result", ["result"], registry=r
        )
        for result in ("ok", "failed"):
            self.reloads.labels(result)

    def serve(self, host: str, port: int) -> tuple[Any, int]:
        """Start /metrics on host:port (port 0 = free port); returns (server, port)."""
        return serve_registry(self.registry, "controller /metrics", host, port)

    def model_loaded(
        self, model_id: str, profile: str, observation_version: str, plan_hint: str = "none"
    ) -> None:
        """Set the model info labels (`plan_hint`: the planner whose values the network reads;
        a deviation model's version is in `model_id`)."""
        self.model.info(
            {
                "model_id": model_id,
                "profile": profile,
                "observation_version": observation_version,
                "plan_hint": plan_hint,
            }
        )

    def price_fetch_failed(self, kind: str) -> None:
        """Count one failed fetch by error kind."""
        self.fetch_failures.labels(kind).inc()

    def prices_updated(
        self, hour_start_utc: int, price_cents_per_kwh: float, newest_print_utc: float | None
    ) -> None:
        """Latest complete hour and newest print."""
        self.price.set(price_cents_per_kwh)
        self.price_hour.set(hour_start_utc)
        self._newest_print_utc = math.nan if newest_print_utc is None else newest_print_utc

    def newest_print(self, newest_print_utc: float | None) -> None:
        """Newest print only (no complete hour yet)."""
        self._newest_print_utc = math.nan if newest_print_utc is None else newest_print_utc

    def battery_charge(self, charge_kwh: float | None, as_of_utc: float | None) -> None:
        """Battery state as last received."""
        self.charge.set(math.nan if charge_kwh is None else charge_kwh)
        self._battery_as_of_utc = math.nan if as_of_utc is None else as_of_utc

    def battery_state_rejected(self) -> None:
        """Count a rejected state payload."""
        self.bad_state.inc()

    def decision_made(self, action: str, reason: str, latency_s: float, at_utc: float) -> None:
        """Count a decision and its latency."""
        self.decisions.labels(action, reason).inc()
        self.latency.observe(latency_s)
        self.last_decision.set(at_utc)

    def decision_counted(self, action: str, reason: str) -> None:
        """Count an owner's decision only (see `Metrics.decision_counted`)."""
        self.decisions.labels(action, reason).inc()

    def command_published(self, ok: bool) -> None:
        """Count a publish attempt."""
        self.published.labels("ok" if ok else "failed").inc()

    def _home_metrics(self, r: CollectorRegistry) -> None:
        """Behind the meter: the home's last metered read (docs/HOME.md)."""
        self.home_load = Gauge(
            f"{PREFIX}_home_load_kw",
            "Behind the meter: the home's load in its last 5-minute read the battery reported "
            "(mean kW; NaN before one)",
            registry=r,
        )
        self.home_load.set(math.nan)
        self.home_pv = Gauge(
            f"{PREFIX}_home_pv_kw",
            "Behind the meter: the home's PV (or export) in that read (mean kW)",
            registry=r,
        )
        self.home_pv.set(math.nan)
        self.home_read = Gauge(
            f"{PREFIX}_home_read_timestamp_seconds",
            "End of the home's last 5-minute read the battery reported (UTC)",
            registry=r,
        )

    def mqtt_state(self, connected: bool) -> None:
        """Broker connection state."""
        self.mqtt_connected.set(1 if connected else 0)

    def mark_to_market(self, pnl_cents: float | None) -> None:
        """Running P&L (None: no step's reward is booked yet, shown as NaN)."""
        self.pnl.set(math.nan if pnl_cents is None else pnl_cents)

    def home_power(self, load_kw: float, pv_kw: float, interval_end_utc: int) -> None:
        """The home's last metered read."""
        self.home_load.set(load_kw)
        self.home_pv.set(pv_kw)
        self.home_read.set(interval_end_utc)

    def day_result(self, day_start_utc: int, pnl_cents: float, hindsight_cents: float) -> None:
        """The last complete Chicago day."""
        self.day_start.set(day_start_utc)
        self.day_pnl.set(pnl_cents)
        self.day_hindsight.set(hindsight_cents)

    def day_ahead_known(self, hours: int) -> None:
        """Consecutive day-ahead hours known from the decided hour on (0: none, not fresh)."""
        if self.day_ahead_hours is not None:
            self.day_ahead_hours.set(hours)

    def message_dropped(self, topic: str, error: str) -> None:
        """Count one MQTT message dropped at the callback boundary (mqtt/session.py)."""
        self.messages_dropped.labels(topic, error).inc()

    def storage_failed(self, store: str) -> None:
        """Count one failed write to a store (a full disk, a read-only state dir)."""
        self.storage_failures.labels(store).inc()

    def print_dropped(self) -> None:
        """Count one implausible print (each stamp once)."""
        self.prints_dropped.inc()

    def model_reloaded(self, ok: bool) -> None:
        """Count a SIGHUP reload attempt."""
        self.reloads.labels("ok" if ok else "failed").inc()
