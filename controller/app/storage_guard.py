"""Writes to the state dir that may fail without stopping control (a full disk, an I/O error).

The price and day-ahead caches are expendable: a fetch whose prints cannot be stored decides
from what the store already holds (or idles on a guardrail), and the next fetch brings them
again. A reward that cannot be booked is booked at a later tick. The ledger is not expendable —
a decision it cannot record must not drive the battery, because after a restart the daemon
could decide the step differently — so the loop idles the battery instead
(`REASON_STORAGE_ERROR`) and records that idle once the ledger can be written again
(control_loop.py). Each failure is counted by store in `rtp_battery_storage_failures_total`
and logged once until a write to that store succeeds again (docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TypeVar

from controller.app.ports import Metrics
from controller.errors import StorageWriteError

__all__ = ["StorageGuard"]

log = logging.getLogger(__name__)
T = TypeVar("T")


class StorageGuard:
    """Runs store writes, turning a `StorageWriteError` into None, a count and one log line."""

    def __init__(self, metrics: Metrics) -> None:
        self.metrics = metrics
        self._failing: set[str] = set()

    def attempt(self, store: str, write: Callable[[], T], consequence: str) -> T | None:
        """`write()`, or None when it could not be written (`consequence` says what that
        means to the owner, for the log)."""
        try:
            result = write()
        except StorageWriteError as error:
            self.failed(store, error, consequence)
            return None
        self.succeeded(store)
        return result

    def failed(self, store: str, error: Exception, consequence: str) -> None:
        """Count a failed write, and log it unless `store` is already failing."""
        self.metrics.storage_failed(store)
        if store not in self._failing:
            self._failing.add(store)
            log.error("%s; %s (repeats are only counted until it works again)", error, consequence)

    def succeeded(self, store: str) -> None:
        """A write to `store` worked: say so once if it had failed."""
        if store in self._failing:
            self._failing.discard(store)
            log.info("the %s can be written again", store)

    def write(self, store: str, write: Callable[[], object], consequence: str) -> bool:
        """`attempt` for a write that returns nothing: True when it was written."""
        return self.attempt(store, lambda: write() or True, consequence) is not None
