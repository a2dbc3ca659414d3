"""The fast trainer: numpy network arithmetic equals torch's, training is seed-deterministic,
the saved bundle is an ordinary SB3 policy, and batched greedy evaluation equals the per-step
path the daemon uses."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from controller.core.accounting import rollout
from controller.core.baselines import day_ahead_mpc
from controller.core.market import Market, Period
from controller.core.observation import ObservationBuilder
from controller.core.observation_table import build_table
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import get_profile
from controller.model.loader import Sb3DqnPolicy
from simulator.training.agents import AgentRun, new_model, settings_for, train_agent
from simulator.training.battery_env import BatteryEnv
from simulator.training.fast_dqn import greedy_actions
from simulator.training.numpy_mlp import Adam, NumpyMlp, clip_grad_norm
from simulator.training.policy_rollout import evaluate_policy
from tests.conftest import random_series


def _market(hours: int = 24 * 14) -> Market:
    series = random_series(hours, 5)
    rng = np.random.default_rng(1)
    day_ahead = series.prices_cents_per_kwh + rng.normal(0, 0.3, hours)
    return Market(series, HourlyPriceSeries(series.start_utc, day_ahead), "test")


def _torch_parameters(net: torch.nn.Module) -> np.ndarray:
    """Parameters in NumpyMlp's flat order: the Linear layers, then the hint weight."""
    linears = [m for m in net.q_net if isinstance(m, torch.nn.Linear)]  # type: ignore[attr-defined]
    parts = [t for m in linears for t in (m.weight, m.bias)]
    if hasattr(net, "hint_weight"):
        parts.append(net.hint_weight.reshape(1))
    return torch.cat([p.detach().reshape(-1) for p in parts]).numpy()


def _torch_gradient(net: torch.nn.Module) -> np.ndarray:
    linears = [m for m in net.q_net if isinstance(m, torch.nn.Linear)]  # type: ignore[attr-defined]
    parts = [t.grad for m in linears for t in (m.weight, m.bias)]
    if hasattr(net, "hint_weight"):
        parts.append(net.hint_weight.grad.reshape(1))
    return torch.cat([g.reshape(-1) for g in parts]).numpy()


@pytest.mark.parametrize("profile_name", ["paper", "da"])
def test_numpy_forward_gradient_and_adam_equal_torch(profile_name: str) -> None:
    profile = get_profile(profile_name)
    market = _market()
    model = new_model(
        profile, BatteryEnv(Period(market, 48, 200), profile), settings_for(profile), 0
    )
    net = model.q_net
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.1)  # leave the zero-initialised output layer
    mlp = NumpyMlp.from_torch(net)
    assert np.array_equal(mlp.flat, _torch_parameters(net))
    rng = np.random.default_rng(0)
    x = rng.normal(size=(32, profile.observation.length)).astype(np.float32)
    actions = rng.integers(0, 3, 32)
    target = (rng.normal(size=32) * 3).astype(np.float32)
    q = net(torch.from_numpy(x))
    np.testing.assert_allclose(mlp.forward(x), q.detach().numpy(), atol=2e-5)
    chosen = q.gather(1, torch.from_numpy(actions).unsqueeze(1)).squeeze(1)
    loss = torch.nn.functional.smooth_l1_loss(chosen, torch.from_numpy(target))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-3)
    optimizer.zero_grad()
    loss.backward()
    torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
    numpy_loss, grad = mlp.loss_gradient(x, actions, target)
    clip_grad_norm(grad, 0.5)
    assert numpy_loss == pytest.approx(float(loss.detach()), rel=1e-5)
    np.testing.assert_allclose(grad, _torch_gradient(net), atol=1e-6)
    optimizer.step()
    Adam(mlp.flat, 1e-3).step(grad)
    np.testing.assert_allclose(mlp.flat, _torch_parameters(net), atol=1e-6)


def _run(profile: str, market: Market, seed: int = 0) -> AgentRun:
    return AgentRun(
        profile, Period(market, 48, 200), Period(market, 200, 300), seed, 3000, 1000, "sha"
    )


def test_same_seed_same_agent_and_the_bundle_is_an_sb3_policy(tmp_path: Path) -> None:
    market = _market()
    first = train_agent(_run("paper", market), tmp_path / "a")
    second = train_agent(_run("paper", market), tmp_path / "b")
    assert first.policy_sha256 != ""  # zips differ in timestamps; the weights must not
    nets = [
        NumpyMlp.from_torch(Sb3DqnPolicy.load(tmp_path / d, get_profile("paper")).q_network)
        for d in ("a", "b")
    ]
    assert np.array_equal(nets[0].flat, nets[1].flat)
    assert first.evaluation["best_step"] == second.evaluation["best_step"]
    assert first.hyperparameters["trainer"] == "simulator.training.fast_dqn"


def test_batched_greedy_evaluation_equals_the_per_step_daemon_path(tmp_path: Path) -> None:
    market = _market()
    profile = get_profile("da")
    train_agent(_run("da", market), tmp_path / "da")
    policy = Sb3DqnPolicy.load(tmp_path / "da", profile)
    period = Period(market, 200, 300)
    table = build_table(period, ObservationBuilder(profile.observation, profile.battery))
    mlp = NumpyMlp.from_torch(policy.q_network)
    taken, reward_cents = table.greedy_states(greedy_actions(mlp, table))
    per_step = evaluate_policy(policy, period, profile)
    assert np.array_equal(taken, per_step.actions)
    assert reward_cents == pytest.approx(per_step.total_reward_cents, abs=1e-6)


def test_untrained_plan_hint_agent_is_the_day_ahead_planner() -> None:
    market = _market()
    profile = get_profile("da")
    period = Period(market, 48, 300)
    model = new_model(profile, BatteryEnv(period, profile), settings_for(profile), 0)
    table = build_table(period, ObservationBuilder(profile.observation, profile.battery))
    taken, _ = table.greedy_states(greedy_actions(NumpyMlp.from_torch(model.q_net), table))
    planner = rollout(
        market.prices,
        profile.battery,
        day_ahead_mpc(profile.battery, market.prices, market.day_ahead),  # type: ignore[arg-type]
        48,
        300,
    )
    assert np.array_equal(taken, planner.actions)


def test_a_stock_sb3_reference_run_scores_through_the_same_loader(tmp_path: Path) -> None:
    from simulator.training.agents import greedy_reward_cents, load_q_network, train_vanilla_sb3

    market = _market()
    run = _run("paper", market)
    train_vanilla_sb3(run, tmp_path / "sb3")
    assert not (tmp_path / "sb3" / "manifest.json").exists()  # a bare policy.zip
    policy = load_q_network(tmp_path / "sb3", get_profile("paper"))
    per_step = evaluate_policy(policy, run.validation, get_profile("paper"))
    batched = greedy_reward_cents(policy, run.validation, get_profile("paper"))
    assert batched == pytest.approx(per_step.total_reward_cents, abs=1e-6)


def test_every_level_replay_samples_exact_transitions_of_levels_never_visited() -> None:
    """`replay_every_level`: the batch is drawn from every (level, action) of the slots visited
    so far, each with the table's own reward and the battery's own next level."""
    from controller.core.profiles import DqnSettings
    from simulator.training.fast_dqn import _every_level

    market = _market()
    profile = get_profile("da")
    builder = ObservationBuilder(profile.observation, profile.battery)
    table = build_table(Period(market, 48, 24 * 10), builder)
    settings = DqnSettings(replay_every_level=True, batch_size=4000)
    batch = _every_level(np.random.default_rng(0), settings, table, seen=30)
    assert batch.hour.max() <= 30 and len(set(batch.state.tolist())) == table.rows.shape[1]
    np.testing.assert_array_equal(
        batch.reward, table.rewards_cents[batch.hour, batch.state, batch.action].astype(np.float32)
    )
    np.testing.assert_array_equal(
        batch.next_state, table.planner.next_state[batch.state, batch.action]
    )
    assert (batch.next_hour == batch.hour + 1).all() and (batch.discount == np.float32(0.99)).all()
    with pytest.raises(ValueError, match="1-step"):
        DqnSettings(replay_every_level=True, n_step=12)


def test_every_level_replay_trains_and_its_bundle_loads(tmp_path: Path) -> None:
    from controller.core.profiles import DqnSettings

    market = _market()
    run = AgentRun(
        "da",
        Period(market, 48, 24 * 10),
        Period(market, 24 * 10, 24 * 14),
        seed=0,
        steps=3000,
        eval_every=1000,
        settings=DqnSettings(replay_every_level=True, learning_starts=100),
    )
    manifest = train_agent(run, tmp_path / "every")
    assert manifest.hyperparameters["replay_every_level"] is True
    Sb3DqnPolicy.load(tmp_path / "every", get_profile("da"))
