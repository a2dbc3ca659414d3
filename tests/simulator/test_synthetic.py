import numpy as np

from simulator.world.synthetic import synthetic_series

START = 1_748_736_000  # 2025-06-01T00:00:00Z


def test_same_seed_same_series_and_comed_like_levels() -> None:
    a = synthetic_series(START, 24 * 60, seed=3)
    b = synthetic_series(START, 24 * 60, seed=3)
    c = synthetic_series(START, 24 * 60, seed=4)
    assert np.array_equal(a.prices_cents_per_kwh, b.prices_cents_per_kwh)
    assert not np.array_equal(a.prices_cents_per_kwh, c.prices_cents_per_kwh)
    prices = a.prices_cents_per_kwh
    assert 1.5 < float(np.median(prices)) < 4.0 and not a.gaps()
    by_hour = prices.reshape(-1, 24).mean(axis=0)
    assert by_hour.argmax() != by_hour.argmin()
