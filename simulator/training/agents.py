"""Train a named agent (a profile) on one period, choosing its checkpoint on another.

An agent is a profile: battery + observation spec + trainer settings (`Profile.training`),
recorded in the bundle's manifest. Training uses the fast trainer (`fast_dqn`); profiles with
a plan hint use the `PlanHintDQNPolicy` Q-network. The checkpoint with the best greedy reward
on the validation period is kept — the test period is never looked at.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.core.market import Period
from controller.core.observation import ObservationBuilder
from controller.core.observation_table import ObservationTable, build_table
from controller.core.optimum import Planner
from controller.core.profiles import DqnSettings, Profile, get_profile
from controller.core.timestamps import format_iso_utc
from controller.errors import PriceSeriesTooShortError
from controller.model.bundle import (
    CURVE_FILE,
    MANIFEST_FILE,
    POLICY_FILE,
    Manifest,
    write_manifest,
)
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import atomic_write_text
from simulator.training.battery_env import BatteryEnv
from simulator.training.fast_dqn import (
    BatchedQ,
    EvalPoint,
    TrainingTable,
    greedy_actions,
    train_dqn,
)
from simulator.training.numpy_mlp import NumpyMlp
from simulator.training.table_access import StepTable
from simulator.training.train import MIN_TRAINING_HOURS, warn_if_under_a_week

__all__ = [
    "AgentRun",
    "TableFit",
    "fit_and_save",
    "greedy_reward_cents",
    "load_q_network",
    "new_model",
    "optimum_cents",
    "run_from_files",
    "settings_for",
    "train_agent",
    "train_vanilla_sb3",
]

PAPER_STEPS = 200_000
PAPER_EVAL_EVERY = 10_000


@dataclass(frozen=True)
class AgentRun:
    """What to train: profile, periods, seed, budget."""

    profile: str
    train: Period
    validation: Period
    seed: int
    steps: int = PAPER_STEPS
    eval_every: int = PAPER_EVAL_EVERY
    training_sha256: str = ""
    settings: DqnSettings | None = None
    """Trainer settings instead of the profile's (ablations); recorded in the manifest."""

    def require_training_hours(self) -> None:
        """Refuse a training period under `MIN_TRAINING_HOURS`, naming the file; warn under a week.

        The period, not the file, is what is trained on: a long file cut by `--validate-from`
        near its start trains on its first hours only.
        """
        train = self.train
        prices = train.market.prices
        if train.hours < MIN_TRAINING_HOURS:
            raise PriceSeriesTooShortError(
                prices.source or "<prices>",
                train.hours,
                MIN_TRAINING_HOURS,
                f"{len(prices)} hours of prices leave training period {train.label or '?'} "
                f"only {train.hours} hours after its first {train.first_index} (observation "
                f"history), but training needs at least {MIN_TRAINING_HOURS} (one whole daily "
                "price cycle); fetch a longer range or move --validate-from later",
            )
        warn_if_under_a_week(train.hours, prices.source or train.label)


def run_from_files(
    profile_name: str,
    prices: Path,
    day_ahead: Path | None,
    validation: tuple[str | None, str | None],
    *,
    seed: int,
    steps: int,
    eval_every: int,
    learning_rate: float | None,
) -> AgentRun:
    """`rtp-battery train --trainer fast`: the periods and settings from files and options.

    With a validation start the checkpoint is chosen on the hours from then on (to its end)
    and training uses the hours before; without one, both are the whole series.
    """
    import dataclasses

    from controller.core.market import Market
    from controller.price_files import load_price_file, price_file_sha256
    from simulator.evaluation.markets import day_ahead_for, period

    series = load_price_file(prices)
    market = Market(series, day_ahead_for(series, day_ahead) if day_ahead else None, series.name)
    validate_from, validate_until = validation
    if validate_from:
        train_period = period(market, None, validate_from)
        validation_period = period(market, validate_from, validate_until)
    else:
        train_period = validation_period = period(market, None, None)
    profile_settings = settings_for(get_profile(profile_name))
    settings = dataclasses.replace(
        profile_settings, learning_rate=learning_rate or profile_settings.learning_rate
    )
    sha256 = price_file_sha256(prices)
    return AgentRun(
        profile_name, train_period, validation_period, seed, steps, eval_every, sha256, settings
    )


def settings_for(profile: Profile) -> DqnSettings:
    """The profile's trainer settings (typed: `Profile.training`)."""
    return profile.training


def new_model(profile: Profile, env: BatteryEnv, settings: DqnSettings, seed: int) -> Any:
    """An SB3 DQN holding the initial weights (and, later, the trained ones) for saving."""
    import torch
    from stable_baselines3 import DQN

    from controller.model.plan_hint import PlanHintDQNPolicy

    torch.set_num_threads(1)  # two threads are 5-8x slower here; before any torch work
    policy: Any = PlanHintDQNPolicy if profile.observation.hint != "none" else "MlpPolicy"
    return DQN(
        policy,
        env,
        learning_rate=settings.learning_rate,
        buffer_size=1,  # the fast trainer keeps its own replay buffer
        learning_starts=settings.learning_starts,
        batch_size=settings.batch_size,
        gamma=settings.gamma,
        train_freq=settings.train_freq,
        target_update_interval=settings.target_update_interval,
        exploration_fraction=settings.exploration_fraction,
        max_grad_norm=settings.max_grad_norm,
        policy_kwargs={"net_arch": list(settings.net_arch)},
        seed=seed,
        device="cpu",
        verbose=0,
    )


def train_agent(run: AgentRun, out: Path, progress: bool = False, name: str = "") -> Manifest:
    """Train, keep the best validation checkpoint, write `<out>/{policy.zip,manifest.json}`.

    `name` is the bundle's name (default: the output directory's).
    """
    run.require_training_hours()
    started = time.monotonic()
    profile = get_profile(run.profile)
    settings = run.settings or settings_for(profile)
    builder = ObservationBuilder(profile.observation, profile.battery)
    train_table = build_table(run.train, builder)
    same = run.validation == run.train  # paper style: the checkpoint is chosen on the train hours
    validation_table = train_table if same else build_table(run.validation, builder)
    model = new_model(profile, BatteryEnv(run.train, profile), settings, run.seed)
    fit = TableFit(train_table, validation_table, settings, run.steps, run.eval_every, run.seed)
    curve = fit_and_save(model, fit, out, progress)
    return _write_bundle(run, out, name or out.name, profile, settings, curve, started)


@dataclass(frozen=True)
class TableFit:
    """What the fast trainer fits: the tables, the settings and the budget."""

    train: TrainingTable | StepTable
    validation: TrainingTable | StepTable
    settings: DqnSettings
    steps: int
    eval_every: int
    seed: int


def fit_and_save(model: Any, fit: TableFit, out: Path, progress: bool) -> list[EvalPoint]:
    """Train `model` on the tables (with a progress bar), keep the best validation weights in
    it, save `<out>/policy.zip`, and return the validation curve. Hourly and 5-minute agents
    both train through here."""
    from tqdm import tqdm

    with tqdm(total=fit.steps, disable=not progress, unit="step", desc=f"train {out.name}") as bar:
        best_flat, curve = train_dqn(
            model,
            fit.train,
            fit.validation,
            fit.settings,
            fit.steps,
            fit.eval_every,
            fit.seed,
            on_step=lambda step: bar.update(1000) if step % 1000 == 0 else None,
        )
    mlp = NumpyMlp.from_torch(model.q_net)
    mlp.store_torch(model.q_net, best_flat)
    mlp.store_torch(model.q_net_target, best_flat)
    out.mkdir(parents=True, exist_ok=True)
    model.save(out / POLICY_FILE)
    return curve


def _write_bundle(
    run: AgentRun,
    out: Path,
    name: str,
    profile: Profile,
    settings: DqnSettings,
    curve: list[EvalPoint],
    started: float,
) -> Manifest:
    """The manifest and training curve beside the saved policy.zip."""
    best = max(curve, key=lambda p: p.reward_cents)
    prices = run.train.market.prices
    manifest = write_manifest(
        out,
        name=name,
        profile=profile,
        training_series={
            "name": run.train.label,
            "sha256": run.training_sha256,
            "start_utc": format_iso_utc(prices.hour_start_utc(run.train.first_index)),
            "end_utc": format_iso_utc(prices.hour_start_utc(run.train.last_index)),
            "hours": run.train.hours,
        },
        hyperparameters=settings.as_dict() | {"trainer": "simulator.training.fast_dqn"},
        seed=run.seed,
        steps=run.steps,
        evaluation={
            "every_steps": run.eval_every,
            "validation_period": run.validation.label,
            "best_step": best.step,
            "best_validation_usd": best.reward_cents / 100,
            "train_wall_s": time.monotonic() - started,
        },
        net_arch=settings.net_arch,
    )
    curve_rows = ["step,validation_usd,elapsed_s"] + [
        f"{p.step},{p.reward_cents / 100:.6f},{p.elapsed_s:.2f}" for p in curve
    ]
    atomic_write_text(out / CURVE_FILE, "\n".join(curve_rows) + "\n")
    return manifest


def train_vanilla_sb3(run: AgentRun, out: Path) -> float:
    """The paper protocol on stock SB3 (`DQN.learn`, per-step greedy evaluation): wall seconds.

    The reference the fast trainer is timed against: same steps, same gradient updates, same
    checkpoint rule (best greedy reward on the validation period).
    """
    import shutil
    import tempfile

    import torch
    from stable_baselines3 import DQN

    from simulator.training.train import TrainConfig, make_callback

    run.require_training_hours()
    torch.set_num_threads(1)
    started = time.monotonic()
    profile = get_profile(run.profile)
    env = BatteryEnv(run.train, profile)
    model = DQN("MlpPolicy", env, learning_rate=1e-4, seed=run.seed, device="cpu", verbose=0)
    optimum_usd = optimum_cents(run.validation, profile) / 100
    config = TrainConfig(prices=Path("-"), out=out, steps=run.steps, seed=run.seed, progress=False)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out) as scratch:
        best_path = Path(scratch) / POLICY_FILE
        callback = make_callback(run.validation, profile, config, optimum_usd, best_path, [])
        model.learn(total_timesteps=run.steps, callback=callback)
        shutil.move(str(best_path), out / POLICY_FILE)
    return time.monotonic() - started


def load_q_network(bundle: Path, profile: Profile) -> Sb3DqnPolicy:
    """A bundle's verified policy (the daemon's loader and forward pass, batched here)."""
    if not (bundle / MANIFEST_FILE).is_file():  # a stock-SB3 reference run writes no manifest
        return Sb3DqnPolicy.from_policy_zip(bundle / POLICY_FILE, profile, [64, 64])
    return Sb3DqnPolicy.load(bundle, profile)


def optimum_cents(period: Period, profile: Profile) -> float:
    """Perfect-foresight optimum of a period (as `accounting.rollout` would score it)."""
    prices = period.market.prices.prices_cents_per_kwh
    planner = Planner(profile.battery)
    start, end = period.first_index, period.last_index
    return planner.solve(float(prices[start - 1]), prices[start:end]).value_cents


def greedy_reward_cents(
    q_network: BatchedQ, period: Period, profile: Profile, table: ObservationTable | None = None
) -> float:
    """Greedy total reward of a Q-network over a period (batched; equals the per-step path)."""
    if table is None:
        table = build_table(period, ObservationBuilder(profile.observation, profile.battery))
    return table.greedy_states(greedy_actions(q_network, table))[1]
