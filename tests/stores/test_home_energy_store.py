"""The home's metered intervals in SQLite: first reading wins, the net load before a step is the
contiguous run back to the first gap, a corrupt file starts empty."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.stores.home_energy import HomeEnergyStore

T0 = 1_719_853_200  # 2024-07-01T17:00:00Z


def test_first_reading_wins_and_a_change_is_a_conflict(tmp_path: Path) -> None:
    store = HomeEnergyStore(tmp_path / "home.sqlite3")
    assert store.add([(T0, 0.2, 0.05), (T0 + 300, 0.1, 0.0)], 1.0).added == 2
    again = store.add([(T0, 0.2, 0.05), (T0 + 300, 0.3, 0.0), (T0 + 600, 0.4, 0.1)], 2.0)
    assert (again.added, again.conflicts) == (1, 1)
    assert store.net_of(T0 + 300) == 0.1
    assert store.net_of(T0 + 900) is None


def test_the_net_before_a_step_stops_at_the_first_gap(tmp_path: Path) -> None:
    store = HomeEnergyStore(tmp_path / "home.sqlite3")
    store.add([(T0 + k * 300, 0.1 * k, 0.0) for k in range(6) if k != 2], 1.0)
    np.testing.assert_allclose(store.net_before(T0 + 5 * 300, 100), [0.3, 0.4, 0.5])
    np.testing.assert_allclose(store.net_before(T0 + 5 * 300, 2), [0.4, 0.5])
    assert store.net_before(T0 + 7 * 300, 100).size == 0  # the interval before it is missing
    np.testing.assert_allclose(store.net_before(T0 + 300, 100), [0.0, 0.1])


def test_a_corrupt_file_is_moved_aside(tmp_path: Path) -> None:
    path = tmp_path / "home.sqlite3"
    path.write_bytes(b"not a database at all" * 100)
    store = HomeEnergyStore(path)
    assert store.add([(T0, 0.2, 0.0)], 1.0).added == 1
    assert list(tmp_path.glob("home.sqlite3.corrupt-*"))
