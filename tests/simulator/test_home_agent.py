"""The 5-minute agent behind the meter (`da5-home`): its table is the daemon's builder row for
row, its greedy walk is the rollout, its untrained network is the home `nowcast_mpc`, and a
trained bundle loads and scores what the table said."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.core.home import HomeBattery
from controller.core.home_energy import HomeEnergy
from controller.core.home_nowcast import HomeNowcastRule, slot_view_at
from controller.core.home_rollout import home_rollout
from controller.core.profiles import get_profile
from controller.core.slots import DEFAULT_TIMING
from controller.model.loader import Sb3DqnPolicy
from simulator.training.home_table import home_policy_decide
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.world.household import DEFAULT_HOUSEHOLD, synthesize_household
from tests.intra_hour_market import spiky_market

PROFILE = get_profile("da5-home")
WEEK_S = 7 * 86_400


@pytest.fixture(scope="module")
def run() -> SlotAgentRun:
    market = spiky_market(hours=132)
    load = synthesize_household(
        market.start_utc - WEEK_S, market.hour_start_utc(132), DEFAULT_HOUSEHOLD, 0, 300
    )
    return SlotAgentRun(
        "da5-home",
        market,
        (60, 100),
        (100, 132),
        seed=1,
        steps=2000,
        eval_every=500,
        home_load=load,
    )


def test_table_rows_are_the_builders_and_the_walk_is_the_rollout(run: SlotAgentRun) -> None:
    table = run.home_table(run.validation_hours)
    market, history = run.home_market(run.validation_hours)
    builder = run.builder()
    view = slot_view_at(run.market, run.validation_hours[0], 12, DEFAULT_TIMING)
    net = np.concatenate([history, market.net_kwh])
    rng = np.random.default_rng(0)
    pairs = zip(rng.integers(0, len(market), 12), rng.integers(0, 1621, 12), strict=True)
    for step, state in pairs:
        want = builder.build_levels(
            view(int(step)), np.array([state / 120]), net[: len(history) + int(step)]
        )
        assert np.array_equal(table.observe(np.array([step]), np.array([state])), want)
    # an untrained plan-hint network: the walk, the per-step rollout and the home nowcast agree
    from simulator.training.agents import new_model
    from simulator.training.numpy_mlp import NumpyMlp
    from simulator.training.slot_agents import SlotSpaces

    model = new_model(PROFILE, SlotSpaces(PROFILE.observation_length), PROFILE.training, 0)  # type: ignore[arg-type]
    mlp = NumpyMlp.from_torch(model.q_net)
    battery = HomeBattery(PROFILE.battery, PROFILE.home, PROFILE.cadence)  # type: ignore[arg-type]
    decide = home_policy_decide(
        builder, mlp.forward, run.market, market, run.validation_hours[0], history
    )
    rollout = home_rollout(battery, market, decide)
    assert table.greedy_reward(mlp) == pytest.approx(rollout.profit_cents, abs=1e-9)
    assert PROFILE.slot_observation is not None
    nowcast = HomeNowcastRule(
        battery,
        run.market,
        market,
        run.validation_hours[0],
        estimate=PROFILE.slot_observation.hint_estimate,
        history_net_kwh=history,
    )
    planned = home_rollout(battery, market, nowcast)
    assert np.array_equal(planned.actions, rollout.actions)
    assert (rollout.meter_kwh >= -1e-12).all()  # export "none": nothing leaves the house


def test_a_trained_bundle_loads_and_scores_what_the_table_said(
    run: SlotAgentRun, tmp_path: Path
) -> None:
    manifest = train_slot_agent(run, tmp_path / "home")
    assert manifest.profile == "da5-home"
    policy = Sb3DqnPolicy.load(tmp_path / "home", PROFILE)
    market, history = run.home_market(run.validation_hours)
    decide = home_policy_decide(
        run.builder(), policy.forward, run.market, market, run.validation_hours[0], history
    )
    battery = HomeBattery(PROFILE.battery, PROFILE.home, PROFILE.cadence)  # type: ignore[arg-type]
    rollout = home_rollout(battery, market, decide)
    assert rollout.profit_cents / 100 == pytest.approx(
        manifest.evaluation["best_validation_usd"], abs=1e-6
    )


def test_a_home_profile_needs_the_load_and_only_it() -> None:
    market = spiky_market(hours=96)
    with pytest.raises(ValueError, match="--load FILE"):
        SlotAgentRun("da5-home", market, (48, 70), (70, 96), seed=0)
    load = synthesize_household(
        market.start_utc, market.hour_start_utc(96), DEFAULT_HOUSEHOLD, 0, 300
    )
    with pytest.raises(ValueError, match="only a home profile"):
        SlotAgentRun("da5", market, (48, 70), (70, 96), seed=0, home_load=load)


def test_savings_adds_the_home_bundles_row(
    run: SlotAgentRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from controller.cli import main
    from controller.core.print_series import PrintSeries
    from controller.home_files import save_home_file
    from controller.price_files import save_price_file, save_print_file

    train_slot_agent(
        SlotAgentRun(
            "da5-home",
            run.market,
            (60, 100),
            (100, 132),
            seed=3,
            steps=500,
            eval_every=500,
            home_load=run.home_load,
        ),
        tmp_path / "bundle",
    )
    market = run.market
    assert market.day_ahead is not None and isinstance(run.home_load, HomeEnergy)
    save_print_file(
        tmp_path / "prints.csv",
        PrintSeries(market.start_utc + 300, market.prints_cents_per_kwh.ravel()),
    )
    save_price_file(tmp_path / "day_ahead.csv", market.day_ahead)
    save_home_file(run.home_load, tmp_path / "load.csv")
    args = [
        "savings",
        "--prices",
        str(tmp_path / "prints.csv"),
        "--day-ahead",
        str(tmp_path / "day_ahead.csv"),
        "--load",
        str(tmp_path / "load.csv"),
        "--out",
        str(tmp_path / "out"),
        "--no-progress",
    ]
    assert main([*args, "--bundle", str(tmp_path / "bundle")]) == 0
    printed = capsys.readouterr().out
    assert "export none" in printed and "saved: bundle (trained)" in printed
    assert main([*args, "--bundle", str(tmp_path / "bundle"), "--export", "full"]) == 2
    assert "was trained for export none" in capsys.readouterr().err


def test_a_home_agent_refuses_load_read_less_often_than_it_decides() -> None:
    """A 30-minute read split into 5-minute steps would show the row the rest of the
    interval's load before it happens."""
    market = spiky_market(hours=96)
    load = synthesize_household(
        market.start_utc - WEEK_S, market.hour_start_utc(96), DEFAULT_HOUSEHOLD, 0, 1800
    )
    with pytest.raises(ValueError, match="30-minute intervals"):
        SlotAgentRun("da5-home", market, (48, 70), (70, 96), seed=0, home_load=load)


def test_the_sdp_hinted_home_agent_starts_as_the_home_sdp(run: SlotAgentRun) -> None:
    """`da5-home-sdp`: its untrained network decides what the home `sdp_mpc` decides on the
    bundle's deviation model (fitted on the training hours only)."""
    import dataclasses

    from controller.core.home_sdp import HomeSdpRule
    from simulator.training.agents import new_model
    from simulator.training.numpy_mlp import NumpyMlp
    from simulator.training.slot_agents import SlotSpaces

    profile = get_profile("da5-home-sdp")
    sdp_run = dataclasses.replace(run, profile="da5-home-sdp", validation_hours=(100, 112))
    assert sdp_run.fitted_model is not None
    market, history = sdp_run.home_market(sdp_run.validation_hours)
    model = new_model(profile, SlotSpaces(profile.observation_length), profile.training, 0)  # type: ignore[arg-type]
    mlp = NumpyMlp.from_torch(model.q_net)
    battery = HomeBattery(profile.battery, profile.home, profile.cadence)  # type: ignore[arg-type]
    builder = sdp_run.builder()
    decide = home_policy_decide(builder, mlp.forward, run.market, market, 100, history)
    rollout = home_rollout(battery, market, decide)
    rule = HomeSdpRule(
        battery, run.market, market, 100, sdp_run.fitted_model, history_net_kwh=history
    )
    planned = home_rollout(battery, market, rule)
    assert np.array_equal(planned.actions, rollout.actions)
    assert len(set(rollout.actions.tolist())) > 1  # it moves: not idle throughout
    assert 1 <= builder.hint_solves <= 2  # one solve per run, not one per slot
