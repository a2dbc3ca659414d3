"""DQN trainer, paper protocol by default — reads top to bottom (after CleanRL's dqn.py).

Protocol (docs/ARCHITECTURE.md): SB3 DQN, MlpPolicy, SB3 defaults, learning rate 1e-4; the training
series on a loop for 200,000 steps; every 10,000 steps a greedy evaluation over the full series;
the best evaluation's weights are the trained agent. Writes a bundle
`<out>/{policy.zip, manifest.json, training_curve.csv}`.
"""

from __future__ import annotations

import csv
import io
import logging
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.core.market import Period
from controller.core.optimum import perfect_foresight
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import Profile, get_profile
from controller.core.timestamps import format_iso_utc
from controller.model.bundle import (
    CURVE_FILE,
    POLICY_FILE,
    Manifest,
    write_manifest,
)
from controller.model.loader import Sb3DqnPolicy
from controller.price_files import atomic_write_text, load_price_file, price_file_sha256
from simulator.training.battery_env import BatteryEnv
from simulator.training.policy_rollout import evaluate_policy

__all__ = ["MIN_TRAINING_HOURS", "TrainConfig", "make_callback", "train", "warn_if_under_a_week"]

log = logging.getLogger(__name__)

MIN_TRAINING_HOURS = 24
"""Decided hours training needs after the observation history: one whole day.

A day is the shortest span with a full daily price cycle (a cheap night to charge in, an
expensive afternoon to sell in); on fewer hours the greedy evaluation that picks the checkpoint
scores next to nothing and the "trained" agent is noise. It is deliberately not a week, because
smoke tests and the fast-trainer checks train on 6–8 days."""
WEEK_HOURS = 7 * 24
"""Below this many training hours a warning is logged: the agent never sees a whole week."""


def warn_if_under_a_week(training_hours: int, what: str) -> None:
    """Say so (on stderr, via logging) when an agent is trained on less than a week."""
    if training_hours < WEEK_HOURS:
        log.warning(
            "%s: training on %d hours (under a week, %d): the agent sees no weekly cycle and "
            "will not generalise; use months of prices for a real agent",
            what,
            training_hours,
            WEEK_HOURS,
        )


@dataclass
class TrainConfig:
    """Trainer arguments; defaults are the paper protocol."""

    prices: Path
    """Training price CSV (gap-free)."""
    out: Path
    """Bundle directory to write (created)."""
    steps: int = 200_000
    """Environment steps in total (the series is looped)."""
    seed: int = 0
    """Seed for SB3 / torch / numpy: same seed, same agent."""
    eval_every: int = 10_000
    """Greedy full-series evaluation interval in steps (and once at the end)."""
    learning_rate: float = 1e-4
    """Adam learning rate (the paper's 1e-4; everything else is SB3's default)."""
    profile: str = "paper"
    """MDP profile (see controller/core/profiles.py)."""
    name: str = ""
    """Bundle name; defaults to the output directory's name."""
    progress: bool = True
    """Show a progress bar on stderr."""
    dqn_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra DQN arguments (not the paper protocol; recorded in the manifest)."""


@dataclass
class CurvePoint:
    """One greedy evaluation during training (a row of training_curve.csv)."""

    step: int
    profit_usd: float
    pct_of_optimum: float
    best_profit_usd: float
    elapsed_s: float


def _hyperparameters(model: Any) -> dict[str, Any]:
    names = [
        "learning_rate",
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "gamma",
        "gradient_steps",
        "target_update_interval",
        "exploration_fraction",
        "exploration_initial_eps",
        "exploration_final_eps",
        "max_grad_norm",
    ]
    values: dict[str, Any] = {name: getattr(model, name) for name in names}
    values["train_freq"] = [model.train_freq.frequency, model.train_freq.unit.value]
    values["policy"] = "MlpPolicy"
    values["net_arch"] = list(model.policy.net_arch)
    return values


def _curve_csv(points: list[CurvePoint]) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["step", "profit_usd", "pct_of_optimum", "best_profit_usd", "elapsed_s"])
    for p in points:
        writer.writerow(
            [
                p.step,
                f"{p.profit_usd:.6f}",
                f"{p.pct_of_optimum:.4f}",
                f"{p.best_profit_usd:.6f}",
                f"{p.elapsed_s:.2f}",
            ]
        )
    return out.getvalue()


def make_callback(
    series: HourlyPriceSeries | Period,
    profile: Profile,
    config: TrainConfig,
    optimum_usd: float,
    best_path: Path,
    curve: list[CurvePoint],
) -> Any:
    """SB3 callback: greedy per-step evaluation every `eval_every` steps, best kept on disk."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class GreedyEvaluation(BaseCallback):
        """Evaluate greedily every `eval_every` steps; keep the best weights on disk."""

        def __init__(self) -> None:
            super().__init__()
            self.best_profit_usd = float("-inf")
            self.started = time.monotonic()
            self.bar = tqdm(
                total=config.steps,
                disable=not config.progress,
                unit="step",
                desc=f"train {config.name or config.out.name}",
                mininterval=0.5,
            )

        def _evaluate(self) -> None:
            policy = Sb3DqnPolicy(self.model.q_net, "training")  # type: ignore[attr-defined]
            profit = evaluate_policy(policy, series, profile).profit_usd
            if profit > self.best_profit_usd:
                self.best_profit_usd = profit
                self.model.save(best_path)
            pct = 100.0 * profit / optimum_usd if optimum_usd else 0.0
            curve.append(
                CurvePoint(
                    self.num_timesteps,
                    profit,
                    pct,
                    self.best_profit_usd,
                    time.monotonic() - self.started,
                )
            )
            self.bar.set_postfix(
                eval_usd=f"{profit:.2f}", best_usd=f"{self.best_profit_usd:.2f}", pct=f"{pct:.1f}"
            )

        def _on_step(self) -> bool:
            self.bar.update(1)
            if self.num_timesteps % config.eval_every == 0:
                self._evaluate()
            return True

        def _on_training_end(self) -> None:
            if not curve or curve[-1].step != self.num_timesteps:
                self._evaluate()
            self.bar.close()

    return GreedyEvaluation()


def _training_series(path: Path, profile: Profile) -> HourlyPriceSeries:
    """The training prices, long enough for the profile (a short file is refused, not used)."""
    series = load_price_file(path)
    history_hours = profile.observation.n_prices
    series.require_hours(
        history_hours + MIN_TRAINING_HOURS,
        f"training profile {profile.name!r} ({history_hours} hours of observation history, "
        f"then at least {MIN_TRAINING_HOURS} training hours: one whole daily price cycle)",
    )
    warn_if_under_a_week(len(series) - history_hours, str(path))
    return series


def train(config: TrainConfig) -> Manifest:
    """Train one agent and write its bundle; returns the manifest written."""
    import torch
    from stable_baselines3 import DQN

    torch.set_num_threads(1)
    profile = get_profile(config.profile)
    series = _training_series(config.prices, profile)
    env = BatteryEnv(series, profile)
    optimum = perfect_foresight(series, profile.battery, profile.observation.n_prices)
    model = DQN(
        "MlpPolicy",
        env,
        learning_rate=config.learning_rate,
        seed=config.seed,
        device="cpu",
        verbose=0,
        **config.dqn_kwargs,
    )
    curve: list[CurvePoint] = []
    started = time.monotonic()
    config.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=config.out) as scratch:
        best_path = Path(scratch) / POLICY_FILE
        callback = make_callback(series, profile, config, optimum.value_usd, best_path, curve)
        model.learn(total_timesteps=config.steps, callback=callback)
        shutil.move(str(best_path), config.out / POLICY_FILE)
    best = max(curve, key=lambda p: p.profit_usd)
    manifest = write_manifest(
        config.out,
        name=config.name or config.out.name,
        profile=profile,
        training_series={
            "name": series.name,
            "sha256": price_file_sha256(config.prices),
            "start_utc": format_iso_utc(series.start_utc),
            "end_utc": format_iso_utc(series.end_utc),
            "hours": len(series),
        },
        hyperparameters=_hyperparameters(model) | {"extra": config.dqn_kwargs},
        seed=config.seed,
        steps=config.steps,
        evaluation={
            "every_steps": config.eval_every,
            "best_step": best.step,
            "best_profit_usd": best.profit_usd,
            "optimum_usd": optimum.value_usd,
            "best_pct_of_optimum": best.pct_of_optimum,
            "train_wall_s": time.monotonic() - started,
        },
        net_arch=list(model.policy.net_arch),
    )
    atomic_write_text(config.out / CURVE_FILE, _curve_csv(curve))
    return manifest
