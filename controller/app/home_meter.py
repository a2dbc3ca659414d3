"""The home behind the meter, as the loop knows it: the battery's metered intervals, stored.

A battery behind the meter reports the home's last 5-minute intervals on every state
(wire/messages.py `home_intervals`, validated there like every payload). Each tick stores what
the latest state carries (the same interval arrives many times; the first reading wins) and a
decision reads the net load before its step from the store, back to the first gap — the very
history the offline rollout of the same days has (core/home_nowcast.step_inputs). A policy
that needs the last hour of it and does not have it idles with the guardrail `stale_home_load`
(core/slot_decision.py): a forecast on missing load would plan on load that is not there.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from controller.app.ports import BatteryStateSource, Metrics
from controller.app.storage_guard import StorageGuard
from controller.core.home_planners import FORECAST_DAYS
from controller.stores.home_energy import INTERVAL_S, HomeEnergyStore

__all__ = ["KNOWN_STEPS", "HomeMeter"]

log = logging.getLogger(__name__)

KNOWN_STEPS = (FORECAST_DAYS + 2) * 24 * 3600 // INTERVAL_S
"""Intervals a decision reads back: the forecast's seven days before the published run's
anchor (at most a day before the step), and a day to spare."""


class HomeMeter:
    """Stores the reported intervals and reads the net load before a step."""

    def __init__(
        self,
        battery_state: BatteryStateSource,
        store: HomeEnergyStore,
        storage: StorageGuard,
        metrics: Metrics,
    ) -> None:
        self.battery_state = battery_state
        self.store = store
        self.storage = storage
        self.metrics = metrics
        self.conflicts = 0
        """Intervals the battery reported again with another reading (the first is kept)."""

    def refresh(self, now_utc: float) -> None:
        """Store the intervals of the latest battery state (a failed write is retried with the
        next state: the battery repeats the last two hours)."""
        state = self.battery_state.latest_state()
        if state is None or not state.home_intervals:
            return
        rows = [
            (int(i.interval_end_utc.timestamp()), i.load_kwh, i.pv_kwh)
            for i in state.home_intervals
        ]
        last = state.home_intervals[-1]
        self.metrics.home_power(last.load_kw, last.pv_kw, rows[-1][0])

        def add() -> None:
            result = self.store.add(rows, now_utc)
            if result.conflicts:
                self.conflicts += result.conflicts
                log.warning(
                    "the battery reported %d metered interval(s) again with other readings; "
                    "the first ones are kept",
                    result.conflicts,
                )

        self.storage.write("home_energy", add, "the intervals are stored with a later state")

    def known_net(self, step_start_utc: int) -> NDArray[np.float64]:
        """The net load of the intervals before the step, oldest first, back to the first gap."""
        return self.net_before(step_start_utc, KNOWN_STEPS)

    def net_before(self, end_utc: int, max_steps: int) -> NDArray[np.float64]:
        """The net load of up to `max_steps` intervals ending by `end_utc`, back to a gap."""
        return self.store.net_before(end_utc, max_steps)

    def net_of(self, interval_end_utc: int) -> float | None:
        """One interval's net load (None: not reported yet)."""
        return self.store.net_of(interval_end_utc)
