import math

from hypothesis import given
from hypothesis import strategies as st

from controller.core import battery
from controller.core.actions import ACTION_NAMES, Action
from controller.core.battery import PAPER_BATTERY, BatterySpec

specs = st.builds(
    BatterySpec,
    capacity_kwh=st.floats(1, 30),
    max_energy_per_hour_kwh=st.floats(0.5, 10),
    round_trip_efficiency=st.floats(0.5, 1.0),
    cycle_cost_cents_per_kwh=st.floats(0, 5),
    reserve_kwh=st.just(0.0),
)
actions = st.sampled_from(list(Action))


@given(spec=specs, fraction=st.floats(0, 1), action=actions)
def test_charge_stays_within_capacity_and_rate(
    spec: BatterySpec, fraction: float, action: Action
) -> None:
    charge = spec.capacity_kwh * fraction
    result = battery.step(spec, charge, action)
    assert 0.0 <= result.charge_kwh <= spec.capacity_kwh
    assert abs(result.grid_kwh) <= spec.max_energy_per_hour_kwh + 1e-12
    if action is Action.IDLE:
        assert result.charge_kwh == charge and result.grid_kwh == 0


@given(spec=specs, fraction=st.floats(0, 1), action=actions)
def test_losses_are_the_specified_efficiency(
    spec: BatterySpec, fraction: float, action: Action
) -> None:
    charge = spec.capacity_kwh * fraction
    result = battery.step(spec, charge, action)
    stored_delta = result.charge_kwh - charge
    eta = math.sqrt(spec.round_trip_efficiency)
    if action is Action.CHARGE:
        assert math.isclose(stored_delta, result.grid_kwh * eta, rel_tol=1e-9, abs_tol=1e-9)
    if action is Action.DISCHARGE:
        assert math.isclose(-result.grid_kwh, -stored_delta * eta, rel_tol=1e-9, abs_tol=1e-9)
        assert math.isclose(result.discharged_kwh, -stored_delta, rel_tol=1e-9, abs_tol=1e-12)


@given(fraction=st.floats(0, 1), reserve_fraction=st.floats(0, 0.9))
def test_discharge_never_goes_below_the_reserve(fraction: float, reserve_fraction: float) -> None:
    spec = BatterySpec(reserve_kwh=13.5 * reserve_fraction)
    charge = 13.5 * fraction
    result = battery.step(spec, charge, Action.DISCHARGE)
    assert result.charge_kwh >= min(charge, spec.reserve_kwh) - 1e-12


def test_paper_profile_matches_the_paper_mdp() -> None:
    # w <- w + min(P, W - w) / w <- w - min(P, w), loss-free, from empty
    assert PAPER_BATTERY.initial_charge_kwh == 0
    for w in (0.0, 3.5, 5.0, 8.5, 10.0, 13.5):
        assert battery.step(PAPER_BATTERY, w, Action.CHARGE).charge_kwh == w + min(5.0, 13.5 - w)
        assert battery.step(PAPER_BATTERY, w, Action.DISCHARGE).charge_kwh == w - min(5.0, w)
    assert battery.step(PAPER_BATTERY, 13.5, Action.CHARGE).grid_kwh == 0
    assert battery.step(PAPER_BATTERY, 0.0, Action.DISCHARGE).grid_kwh == 0


def test_action_table_is_the_papers_order() -> None:
    assert [int(a) for a in Action] == [0, 1, 2]
    assert ACTION_NAMES == ("idle", "charge", "discharge")
    assert Action.from_wire_name("charge") is Action.CHARGE


def test_invalid_specs_are_refused() -> None:
    import pytest

    for kwargs in (
        {"capacity_kwh": 0},
        {"round_trip_efficiency": 1.2},
        {"reserve_kwh": 20},
        {"capacity_kwh": float("nan")},
    ):
        with pytest.raises(ValueError, match="invalid battery spec"):
            BatterySpec(**kwargs)  # type: ignore[arg-type]


def test_charging_to_full_never_reports_more_than_the_capacity() -> None:
    """Hypothesis found it: room / eta * eta rounded one ulp above the room."""
    spec = BatterySpec(capacity_kwh=3.031010827001874, max_energy_per_hour_kwh=3.0)
    result = battery.step(spec, spec.capacity_kwh * 0.3389668170144247, Action.CHARGE)
    assert result.charge_kwh == spec.capacity_kwh
