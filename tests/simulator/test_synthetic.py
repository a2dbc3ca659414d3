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


def test_synthetic_prints_have_the_fitted_intra_hour_statistics() -> None:
    from controller.core.intra_hour import IntraHourMarket, slot_rollout
    from controller.core.nowcast import hourly_day_ahead_mpc, nowcast_mpc
    from controller.core.profiles import get_profile
    from simulator.world.synthetic import synthetic_day_ahead, synthetic_prints

    start, hours = 1_717_218_000, 24 * 40
    prints = synthetic_prints(start, hours, seed=4)
    again = synthetic_prints(start, hours, seed=4)
    assert (prints.prices_cents_per_kwh == again.prices_cents_per_kwh).all()
    day_ahead = synthetic_day_ahead(start, hours + 48)
    deviation = prints.prices_cents_per_kwh - np.repeat(day_ahead.prices_cents_per_kwh[:hours], 12)
    spiking = deviation > 8.0
    onsets = float((spiking[1:] & ~spiking[:-1]).mean())
    assert 0.006 < onsets < 0.016  # fitted: 1.0 % of prints start a spike
    calm = deviation[np.abs(deviation) < 8.0]
    assert 1.1 < calm.std() < 1.9  # fitted: sd 1.48 ¢ outside spikes
    market = IntraHourMarket.from_prints(prints, day_ahead)
    battery = get_profile("da5").battery
    nowcast = slot_rollout(market, battery, nowcast_mpc(battery)).profit_cents
    held = slot_rollout(market, battery, hourly_day_ahead_mpc(battery, market)).profit_cents
    assert nowcast > held  # the spikes are visible inside the hour, as in the real prints
