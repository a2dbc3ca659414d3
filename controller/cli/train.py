"""`rtp-battery train`: the paper protocol on stock SB3, or a named agent on the fast trainer."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers
    from controller.core.home_energy import HomeEnergy

__all__ = ["add_train"]


def add_train(sub: Subparsers) -> None:
    """The `train` command group's parser."""
    p = sub.add_parser(
        "train",
        help="train a DQN agent on a price series (paper protocol or a better profile)",
        description="Train a DQN agent. --profile paper (default) with --trainer sb3 is the "
        "paper protocol on stock SB3: SB3 defaults, lr 1e-4, the series on a loop, greedy "
        "full-series evaluation every --eval-every steps, best evaluation kept. --trainer fast "
        "runs the same algorithm ~9x faster (simulator/training/fast_dqn.py) and is the only "
        "trainer for the other profiles (hist, da, da-nohint, da-lossy; da5, da5-fit and "
        "da5-lossy decide every 5-minute slot — da5-sdp on sdp_mpc's plan hint, da5-model with no "
        "hint on --simulated-days — da15-fit every 15 minutes, and need a 5-minute "
        "--prices file; see "
        "controller/core/profiles.py). With --validate-from the checkpoint is chosen on the "
        "hours from then on (to --validate-until) and training uses the hours before. "
        "Writes a model bundle OUT/{policy.zip,manifest.json}.",
    )
    p.add_argument("--prices", type=Path, required=True, help="training price CSV (gap-free)")
    p.add_argument("--out", type=Path, required=True, help="bundle directory to write")
    p.add_argument("--steps", type=int, default=200_000, help="training steps (default 200000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--eval-every",
        type=int,
        default=10_000,
        help="greedy evaluation interval in steps (default 10000)",
    )
    p.add_argument(
        "--learning-rate",
        type=float,
        help="Adam lr (default: the profile's; 1e-4 for all but da5-home's 1e-5)",
    )
    p.add_argument(
        "--profile", default="paper", help="MDP profile: paper (default), hist, da, … or lossy"
    )
    p.add_argument(
        "--trainer",
        choices=("sb3", "fast"),
        help="sb3 = stock SB3 DQN.learn (paper profile only); fast = the same algorithm on "
        "observation tables (default for every profile but paper)",
    )
    p.add_argument(
        "--day-ahead",
        type=Path,
        help="day-ahead price CSV for day-ahead profiles ('same' = a day-ahead-priced series)",
    )
    p.add_argument("--validate-from", help="ISO UTC start of the validation hours (fast trainer)")
    p.add_argument("--validate-until", help="ISO UTC end of the validation hours (default: end)")
    _add_slot_options(p)
    p.add_argument("--name", default="", help="bundle name (default: OUT's directory name)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_train)


def _add_slot_options(p: argparse.ArgumentParser) -> None:
    """The options only 5-minute profiles take."""
    p.add_argument(
        "--simulated-days",
        type=int,
        default=0,
        metavar="N",
        help="5-minute profiles: train on N days of prints the deviation model (fitted on the "
        "days before --validate-until) simulates on the training days' day-ahead prices, "
        "instead of the real training days (da5-model trains this way); default 0",
    )
    p.add_argument(
        "--train-from",
        metavar="ISO_UTC",
        help="5-minute profiles: the first training hour (default: the first after the 48 "
        "hours of history); e.g. a Chicago midnight, so simulated days start on one",
    )
    p.add_argument(
        "--load",
        type=Path,
        metavar="FILE",
        help="home profiles (da5-home): the home's metered load (and PV) — the load CSV or a "
        "Green Button download (docs/HOME.md), covering the week before the training hours too",
    )


def _home_load(path: Path | None) -> HomeEnergy | None:
    """The --load file, read as `savings --load` reads it (None without one)."""
    if path is None:
        return None
    from controller.home_files import load_home_file

    return load_home_file(path)


def _cmd_train(args: argparse.Namespace) -> int:
    from controller.core.profiles import get_profile
    from simulator.training.train import TrainConfig, train

    trainer = args.trainer or ("sb3" if args.profile == "paper" else "fast")
    if get_profile(args.profile).decides_on_prints and args.trainer == "sb3":
        raise ValueError(f"profile {args.profile} trains on the fast trainer only")
    if trainer == "fast" or get_profile(args.profile).decides_on_prints:
        return _train_fast(args)
    if args.profile not in ("paper", "tod", "lossy") or args.day_ahead or args.validate_from:
        raise ValueError(
            "--trainer sb3 runs the paper protocol on one whole series; use --trainer fast "
            "for other profiles, --day-ahead and --validate-from"
        )
    manifest = train(
        TrainConfig(
            prices=args.prices,
            out=args.out,
            steps=args.steps,
            seed=args.seed,
            eval_every=args.eval_every,
            learning_rate=args.learning_rate or 1e-4,
            profile=args.profile,
            name=args.name,
            progress=not args.no_progress,
        )
    )
    ev = manifest.evaluation
    print(
        f"wrote {args.out}: best greedy evaluation ${ev['best_profit_usd']:.2f} at step "
        f"{ev['best_step']} = {ev['best_pct_of_optimum']:.1f} % of the perfect-foresight "
        f"optimum (${ev['optimum_usd']:.2f})"
    )
    return 0


def _train_fast(args: argparse.Namespace) -> int:
    """The fast trainer, on hourly tables or, for 5-minute profiles, on slot tables."""
    from controller.core.profiles import get_profile
    from simulator.training.agents import run_from_files, train_agent
    from simulator.training.slot_agents import slot_run_from_files, train_slot_agent

    slots = get_profile(args.profile).decides_on_prints
    files = (args.profile, args.prices, args.day_ahead, (args.validate_from, args.validate_until))
    options: dict[str, Any] = {
        "seed": args.seed,
        "steps": args.steps,
        "eval_every": args.eval_every,
        "learning_rate": args.learning_rate,
    }
    progress = not args.no_progress
    if slots:
        slot_run = slot_run_from_files(
            *files,
            **options,
            simulated_days=args.simulated_days,
            train_from=args.train_from,
            home_load=_home_load(args.load),
        )
        manifest = train_slot_agent(slot_run, args.out, progress=progress, name=args.name)
    else:
        if args.simulated_days or args.train_from or args.load:
            raise ValueError("--simulated-days, --train-from and --load are for 5-minute profiles")
        run = run_from_files(*files, **options)
        manifest = train_agent(run, args.out, progress=progress, name=args.name)
    ev = manifest.evaluation
    cadence = get_profile(args.profile).cadence
    steps = f" ({cadence.step_s // 60}-minute slots)" if cadence.decides_inside_the_hour else ""
    print(
        f"wrote {args.out}: profile {args.profile}{steps}, best validation "
        f"${ev['best_validation_usd']:.2f} at step {ev['best_step']} on {ev['validation_period']} "
        f"(trained in {ev['train_wall_s']:.0f} s)"
    )
    return 0
