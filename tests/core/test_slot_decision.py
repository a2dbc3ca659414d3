"""The core of a 5-minute slot's decision (guardrails, then the da5-v1 policy)."""

from __future__ import annotations

import dataclasses

import numpy as np

from controller.core.actions import Action
from controller.core.decision import PolicyDecision
from controller.core.guardrails import GuardrailLimits
from controller.core.intra_hour import IntraHourMarket, SlotView
from controller.core.nowcast import nowcast_mpc
from controller.core.profiles import get_profile
from controller.core.slot_decision import decide_slot
from controller.core.slot_observation import DA5_OBSERVATION, SlotObservationBuilder
from controller.core.slots import DEFAULT_TIMING, SLOT_S
from tests.intra_hour_market import spiky_market

BATTERY = get_profile("da5").battery


def _hint_policy(row: np.ndarray) -> PolicyDecision:
    """Acts on the plan hint alone: what an untrained plan-hint network does."""
    hint = row[-3:]
    return PolicyDecision(Action(int(np.argmax(hint))), tuple(float(v) for v in hint))


def _decide(view: SlotView, charge: float | None, newest: float | None, as_of: float | None):  # type: ignore[no-untyped-def]
    slot_start = view.market.hour_start_utc(view.hour) + view.slot * SLOT_S
    return decide_slot(
        site_id="s",
        view=view,
        now_utc=DEFAULT_TIMING.decision_utc(slot_start),
        newest_print_utc=newest,
        charge_kwh=charge,
        battery_as_of_utc=as_of,
        builder=SlotObservationBuilder(DA5_OBSERVATION, BATTERY),
        policy=_hint_policy,
        model_id="m",
        limits=GuardrailLimits(),
        timing=DEFAULT_TIMING,
    )


def test_a_slot_decision_is_the_policys_with_its_own_id_and_validity() -> None:
    market = spiky_market()
    planner = nowcast_mpc(BATTERY)
    for hour, slot, charge in [(60, 0, 0.0), (60, 5, 5.0), (70, 11, 13.5)]:
        view = SlotView(market, hour, slot, DEFAULT_TIMING.latency_prints)
        slot_start = market.hour_start_utc(hour) + slot * SLOT_S
        decision = _decide(view, charge, slot_start - 300, slot_start)
        assert decision.reason == "policy"
        assert decision.action == planner(view, charge)
        assert (
            decision.hour_start_utc == slot_start and decision.valid_until_utc == slot_start + 300
        )


def _without_prints(market: IntraHourMarket, hour: int, slots: list[int]) -> IntraHourMarket:
    grid = market.prints_cents_per_kwh.copy()
    grid[hour, slots] = np.nan
    return dataclasses.replace(market, prints_cents_per_kwh=grid)


def test_two_missing_prints_idle_one_is_a_gap_and_no_battery_state_idles() -> None:
    market = spiky_market()
    slot_start = market.hour_start_utc(60) + 6 * SLOT_S
    # slot 6 decided with a one-print latency knows prints 0..4 of the hour
    late_market = _without_prints(market, 60, [3, 4])
    late = _decide(SlotView(late_market, 60, 6, 1), 5.0, slot_start - 3 * SLOT_S, slot_start)
    assert (late.action, late.reason) == (Action.IDLE, "stale_prices")
    assert "has arrived" in late.detail
    gap_market = _without_prints(market, 60, [4])
    gap = _decide(SlotView(gap_market, 60, 6, 1), 5.0, slot_start - 2 * SLOT_S, slot_start)
    assert gap.reason == "policy"
    later = _without_prints(market, 60, [5, 6])  # not known yet at slot 6: nothing is late
    assert _decide(SlotView(later, 60, 6, 1), 5.0, slot_start, slot_start).reason == "policy"
    view = SlotView(market, 60, 6, DEFAULT_TIMING.latency_prints)
    blind = _decide(view, None, slot_start - SLOT_S, None)
    assert (blind.action, blind.reason) == (Action.IDLE, "stale_battery_state")


def test_the_offline_twin_idles_on_the_same_stale_slots() -> None:
    from simulator.training.slot_table import slot_policy_decide

    market = _without_prints(spiky_market(), 60, [3, 4])
    builder = SlotObservationBuilder(DA5_OBSERVATION, BATTERY)
    decide = slot_policy_decide(builder, lambda rows: np.tile([0.0, 0.0, 1.0], (len(rows), 1)))
    assert decide(SlotView(market, 60, 6, 1), 5.0) == Action.IDLE
    # slot 5 knows prints 0..3: its newest (3) is missing, but 2 is there
    assert decide(SlotView(market, 60, 5, 1), 5.0) == Action.DISCHARGE
