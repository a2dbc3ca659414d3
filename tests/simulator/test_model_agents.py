"""Agents that learn from the deviation model: the `sdp_mpc`-hinted `da5-sdp` bundle carries
its model and, untrained, acts exactly as `sdp_mpc`; `da5-model` trains on days the model
simulates; the loader, the registry and the metric say which model version plans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.core.intra_hour import slot_rollout
from controller.core.profiles import get_profile
from controller.core.sdp import sdp_mpc
from controller.errors import ModelBundleError
from controller.model.bundle import read_manifest
from controller.model.loader import Sb3DqnPolicy
from controller.registry import load_policy
from simulator.shared_data import REPO_ROOT
from simulator.training.model_prints import simulated_market
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.training.slot_table import slot_policy_decide
from tests.intra_hour_market import spiky_market

SDP = get_profile("da5-sdp")


@pytest.fixture(scope="module")
def untrained_sdp(tmp_path_factory: pytest.TempPathFactory) -> tuple[SlotAgentRun, Path]:
    """A `da5-sdp` bundle after one step: the network is its initialisation."""
    market = spiky_market(hours=120, seed=5)
    run = SlotAgentRun("da5-sdp", market, (48, 96), (96, 120), seed=2, steps=1, eval_every=1)
    out = tmp_path_factory.mktemp("da5-sdp")
    train_slot_agent(run, out)
    return run, out


def test_an_untrained_sdp_hinted_agent_is_sdp_mpc(untrained_sdp: tuple[SlotAgentRun, Path]) -> None:
    run, out = untrained_sdp
    policy = Sb3DqnPolicy.load(out, SDP)
    assert policy.deviation_model is not None
    decide = slot_policy_decide(run.builder(), policy.forward)
    agent = slot_rollout(run.market, SDP.battery, decide, 96, 120)
    planner = slot_rollout(
        run.market, SDP.battery, sdp_mpc(SDP.battery, policy.deviation_model), 96, 120
    )
    np.testing.assert_array_equal(agent.actions, planner.actions)
    assert len(set(agent.actions.ravel())) > 1  # the planner trades on this market


def test_the_bundle_records_its_model_and_the_registry_names_the_planner(
    untrained_sdp: tuple[SlotAgentRun, Path],
) -> None:
    _, out = untrained_sdp
    manifest = read_manifest(out)
    assert manifest.deviation_model is not None
    assert manifest.deviation_model.fitted_start_utc < manifest.deviation_model.fitted_end_utc
    loaded = load_policy(out, SDP)
    assert loaded.plan_hint == "sdp_mpc"
    assert loaded.model_id.endswith(f"+dev{manifest.deviation_model.sha256[:12]}")
    assert load_policy(REPO_ROOT / "models" / "da5-fit", get_profile("da5-fit")).plan_hint == (
        "nowcast_mpc"
    )
    default = REPO_ROOT / "models" / "default"  # the hint-free da5-model agent
    assert load_policy(default, get_profile(read_manifest(default).profile)).plan_hint == "none"


def test_an_sdp_bundle_without_its_model_is_refused(
    untrained_sdp: tuple[SlotAgentRun, Path], tmp_path: Path
) -> None:
    import shutil

    _, out = untrained_sdp
    broken = tmp_path / "broken"
    shutil.copytree(out, broken)
    (broken / "deviation_model.npz").unlink()
    with pytest.raises(ModelBundleError, match="deviation model"):
        Sb3DqnPolicy.load(broken, SDP)


def test_simulated_days_keep_the_hour_of_day_and_their_seed() -> None:
    market = spiky_market(hours=24 * 8, seed=3)
    run = SlotAgentRun("da5-model", market, (48, 144), (144, 192), seed=0, simulated_days=3)
    model = run.fitted_model
    assert model is not None  # simulated days need a model: fitted on the training hours
    sim = simulated_market(market, model, run.fit_hours, 3, seed=4)
    again = simulated_market(market, model, run.fit_hours, 3, seed=4)
    other = simulated_market(market, model, run.fit_hours, 3, seed=5)
    assert sim.hours == 24 * 5  # two days of history, three to train on
    assert (sim.start_utc - market.start_utc) % 86_400 == (48 * 3600) % 86_400
    np.testing.assert_array_equal(sim.prints_cents_per_kwh, again.prints_cents_per_kwh)
    assert not np.array_equal(sim.prints_cents_per_kwh, other.prints_cents_per_kwh)
    assert sim.day_ahead is not None
    day_ahead = sim.day_ahead.prices_cents_per_kwh
    days = {tuple(day_ahead[d * 24 : d * 24 + 24]) for d in range(5)}
    real = market.day_ahead.prices_cents_per_kwh  # type: ignore[union-attr]
    offset = (market.start_utc - market.day_ahead.start_utc) // 3600  # type: ignore[union-attr]
    copies = {tuple(real[offset + h : offset + h + 24]) for h in range(48, 144 - 23, 24)}
    assert days <= copies  # every simulated day is a real training day's day-ahead prices
    np.testing.assert_allclose(sim.billed_cents_per_kwh, sim.prints_cents_per_kwh.mean(axis=1))


def test_a_model_trained_agent_has_no_hint_and_trains_on_simulated_days(tmp_path: Path) -> None:
    market = spiky_market(hours=24 * 6, seed=3)
    run = SlotAgentRun(
        "da5-model",
        market,
        (48, 96),
        (96, 144),
        seed=0,
        steps=500,
        eval_every=250,
        simulated_days=2,
    )
    table = run.training_table()
    assert table.rows.shape[0] == 2 * 24 * 12  # the simulated days, not the real hours
    manifest = train_slot_agent(run, tmp_path / "model")
    assert manifest.hyperparameters["simulated_days"] == 2
    assert manifest.deviation_model is not None
    assert manifest.network is not None and manifest.network.kind == "mlp_q"
    assert load_policy(tmp_path / "model", get_profile("da5-model")).plan_hint == "none"


def test_retrain_refits_the_model_on_the_validation_days_once_the_checkpoint_is_chosen(
    untrained_sdp: tuple[SlotAgentRun, Path], tmp_path: Path
) -> None:
    """`retrain` scores a bundle on days after its validation days: its model then knows every
    day before them; the network (chosen on the train-only model's hint) is the same."""
    from controller.core.timestamps import format_iso_utc

    run, out = untrained_sdp
    manifest = train_slot_agent(run, tmp_path / "refit", refit_through_validation=True)
    plain = read_manifest(out)
    rows = np.random.default_rng(0).normal(size=(50, SDP.observation_length)).astype(np.float32)
    same = Sb3DqnPolicy.load(out, SDP).forward(rows)  # the same seed trains the same network
    np.testing.assert_array_equal(Sb3DqnPolicy.load(tmp_path / "refit", SDP).forward(rows), same)
    assert manifest.deviation_model is not None and plain.deviation_model is not None
    end = format_iso_utc(run.market.hour_start_utc(run.validation_hours[1]))
    assert (plain.deviation_model.fitted_end_utc, manifest.deviation_model.fitted_end_utc) == (
        format_iso_utc(run.market.hour_start_utc(run.train_hours[1])),
        end,
    )
    refitted = Sb3DqnPolicy.load(tmp_path / "refit", SDP).deviation_model
    assert refitted is not None and run.fitted_model is not None
    assert not np.array_equal(refitted.transitions, run.fitted_model.transitions)
    assert read_manifest(tmp_path / "refit") == manifest
