"""The Powerwall bridge's own metrics (`rtp-battery bridge powerwall`), on its own registry and
its own port (`powerwall.metrics_port`): the bridge is a separate process from the controller.

What an owner alerts on: a gateway that refuses or raises (`…_gateway_failures_total`), a
Powerwall left forced (`…_forced`), a charge that is no longer read (`…_state_age_seconds`,
computed at scrape time, so a silent gateway shows as old, never as fresh) and the broker link.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge

from controller.adapters.prometheus.metrics import PREFIX, serve_registry

__all__ = ["COMMAND_OUTCOMES", "GATEWAY_FAILURES", "BridgeMetrics"]

COMMAND_OUTCOMES = ("applied", "rejected", "duplicate", "failed")
"""What became of a command: `applied`, `rejected` (bad payload, expired, not started yet),
`duplicate` (its decision_id was applied already), `failed` (the gateway refused it or the
library raised)."""
GATEWAY_FAILURES = ("drive_refused", "restore_refused", "raised", "no_charge")
"""`drive_refused`: a command's call returned nothing; `restore_refused`: giving the owner's
setting back did; `raised`: the library raised; `no_charge`: a poll got no state of charge,
or one that is not a charge (not a finite number, or outside 0–100 % by more than the bridge's
`CHARGE_TOLERANCE_PERCENT`): either way nothing usable to publish, and the log says which."""


class BridgeMetrics:
    """Every bridge metric; the service and the bridge report into it."""

    def __init__(self, clock: Callable[[], float], registry: CollectorRegistry | None = None):
        self.registry = registry or CollectorRegistry()
        self._clock = clock
        self._state_as_of_utc = math.nan
        self._forced: Callable[[], bool] = lambda: False
        r = self.registry
        self.commands = Counter(
            f"{PREFIX}_bridge_commands", "Battery commands received, by outcome", ["outcome"],
            registry=r,
        )  # fmt: skip
        self.failures = Counter(
            f"{PREFIX}_bridge_gateway_failures",
            "Gateway calls refused or raised, and polls without a valid state of charge, by kind",
            ["kind"],
            registry=r,
        )
        for outcome in COMMAND_OUTCOMES:
            self.commands.labels(outcome)
        for kind in GATEWAY_FAILURES:
            self.failures.labels(kind)
        self.charge = Gauge(
            f"{PREFIX}_bridge_charge_kwh",
            "The gateway's state of charge in kWh at the last poll (NaN when it did not say)",
            registry=r,
        )
        self.charge.set(math.nan)
        self.state_age = Gauge(
            f"{PREFIX}_bridge_state_age_seconds",
            "Age of the last battery state the MQTT client accepted to send (NaN before the first)",
            registry=r,
        )
        self.state_age.set_function(lambda: self._clock() - self._state_as_of_utc)
        self.forced = Gauge(
            f"{PREFIX}_bridge_forced",
            "1 while a command drives the Powerwall, 0 while it runs on the owner's setting",
            registry=r,
        )
        self.forced.set_function(lambda: float(self._forced()))
        self.connected = Gauge(
            f"{PREFIX}_bridge_mqtt_connected", "1 while the bridge is connected to the broker",
            registry=r,
        )  # fmt: skip

    def serve(self, host: str, port: int) -> tuple[Any, int]:
        """Start /metrics on host:port (port 0 = free port); returns (server, port)."""
        return serve_registry(self.registry, "bridge /metrics (powerwall.metrics_port)", host, port)

    def watch_forced(self, is_forced: Callable[[], bool]) -> None:
        """Read whether the gateway is forced at each scrape (the bridge knows, not we)."""
        self._forced = is_forced

    def command_handled(self, outcome: str) -> None:
        """Count one command by the first word of the bridge's outcome (`applied charge`,
        `rejected: expired`, …)."""
        kind = outcome.partition(":")[0].partition(" ")[0]
        self.commands.labels(kind if kind in COMMAND_OUTCOMES else "failed").inc()

    def gateway_failed(self, kind: str) -> None:
        """Count one failure of `GATEWAY_FAILURES`."""
        self.failures.labels(kind).inc()

    def charge_read(self, charge_kwh: float | None) -> None:
        """The charge a poll read (None: the gateway did not say, or the read raised)."""
        self.charge.set(math.nan if charge_kwh is None else charge_kwh)

    def state_published(self, as_of_utc: float) -> None:
        """The MQTT client accepted a state for sending: its age starts again. A publish it
        refused (no connection) does not; a half-open link counts as sent until the client's
        keepalive notices, which `…_mqtt_connected` then shows."""
        self._state_as_of_utc = as_of_utc
