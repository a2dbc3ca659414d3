"""A 5-minute decision's inputs read live from real SQLite stores equal the offline ones:
the same `SlotView`, so the same `da5-v1` rows and the same nowcast plan, bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.app.slot_inputs import HISTORY_HOURS, live_market
from controller.core.intra_hour import SlotView
from controller.core.prints import PricePoint
from controller.core.profiles import get_profile
from controller.core.slot_observation import DA5_OBSERVATION, SlotObservationBuilder
from controller.core.slots import DEFAULT_TIMING, SLOT_S
from controller.stores.day_ahead import DayAheadStore
from controller.stores.prices import PriceStore
from tests.intra_hour_market import spiky_market

BATTERY = get_profile("da5").battery


def test_live_rows_equal_offline_rows_slot_by_slot(tmp_path: Path) -> None:
    offline = spiky_market(hours=90, seed=9)
    assert offline.day_ahead is not None
    prices = PriceStore(tmp_path / "prices.sqlite3")
    day_ahead = DayAheadStore(tmp_path / "day_ahead.sqlite3")
    day_ahead.add(list(offline.day_ahead.points()), received_at_utc=0.0)
    all_prints = [
        (offline.start_utc + 300 * (k + 1), float(v))
        for k, v in enumerate(offline.prints_cents_per_kwh.ravel())
    ]
    offline_builder = SlotObservationBuilder(DA5_OBSERVATION, BATTERY)
    latency = DEFAULT_TIMING.latency_prints
    received = 0
    checked = 0
    for hour in range(60, 75):
        for slot in range(12):
            slot_start = offline.hour_start_utc(hour) + slot * SLOT_S
            decided_at = DEFAULT_TIMING.decision_utc(slot_start)
            # what the ComEd stand-in would have served by then (and one print early: a fast
            # feed must not change the decision)
            known_by = decided_at - DEFAULT_TIMING.publication_delay_s + SLOT_S
            fresh = [(e, v) for e, v in all_prints[received:] if e <= known_by]
            prices.add_prints([PricePoint(e * 1000, v) for e, v in fresh], decided_at)
            received += len(fresh)
            live = live_market(prices, day_ahead, offline.hour_start_utc(hour))
            live_view = SlotView(live, HISTORY_HOURS, slot, latency)
            offline_view = SlotView(offline, hour, slot, latency)
            live_rows = SlotObservationBuilder(DA5_OBSERVATION, BATTERY).build_levels(live_view)
            np.testing.assert_array_equal(live_rows, offline_builder.build_levels(offline_view))
            checked += 1
    assert checked == 15 * 12
