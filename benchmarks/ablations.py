"""DQN options, one at a time: which of them help an agent that learns from scratch?

The agent is `da-nohint` (day-ahead features, plain MLP — the profile where the trainer has
the most to learn). Each variant changes one DQN setting from the paper protocol's (SB3
defaults), then all together; 3 seeds each, both groups of simulator/evaluation/splits.py,
scored out of sample in % of perfect foresight (mean ± sd over seeds, per test period).

    python benchmarks/ablations.py [--seeds 3] [--jobs 2] [--steps 200000]

Writes benchmarks/results/ablations.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from tqdm import tqdm

from controller.core.profiles import DqnSettings, get_profile
from simulator.evaluation import markets
from simulator.evaluation.splits import GROUPS, Group, group_periods
from simulator.shared_data import REPO_ROOT
from simulator.training.agents import (
    AgentRun,
    greedy_reward_cents,
    load_q_network,
    optimum_cents,
    train_agent,
)

RESULTS = REPO_ROOT / "benchmarks" / "results"
PROFILE = "da-nohint"
BASE = DqnSettings()
VARIANTS: dict[str, DqnSettings] = {
    "paper defaults": BASE,
    "double DQN": dataclasses.replace(BASE, double_dqn=True),
    "3-step returns": dataclasses.replace(BASE, n_step=3),
    "target every 2k steps": dataclasses.replace(BASE, target_update_interval=2_000),
    "exploration 30 %": dataclasses.replace(BASE, exploration_fraction=0.3),
    "net 128×128": dataclasses.replace(BASE, net_arch=(128, 128)),
    "lr 3e-4": dataclasses.replace(BASE, learning_rate=3e-4),
    "all of the above": dataclasses.replace(
        BASE,
        double_dqn=True,
        n_step=3,
        target_update_interval=2_000,
        exploration_fraction=0.3,
        net_arch=(128, 128),
        learning_rate=3e-4,
    ),
}


def _job(
    variant: str, group: Group, seed: int, steps: int, out: Path
) -> tuple[str, str, list[float]]:
    train, validation, tests = group_periods(group)
    run = AgentRun(PROFILE, train, validation, seed, steps, settings=VARIANTS[variant])
    train_agent(run, out)
    profile = get_profile(PROFILE)
    q_network = load_q_network(out, profile)
    scores = [
        100 * greedy_reward_cents(q_network, period, profile) / optimum_cents(period, profile)
        for period in tests
    ]
    return variant, group.name, scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200_000, help="environment steps per agent")
    args = parser.parse_args()
    if not markets.available():
        raise SystemExit("the shared price data is missing; set RTP_BATTERY_DATA_DIR")
    results: dict[tuple[str, str], list[list[float]]] = {}
    with tempfile.TemporaryDirectory() as scratch, ProcessPoolExecutor(args.jobs) as pool:
        futures = [
            pool.submit(_job, v, g, s, args.steps, Path(scratch) / f"{i}_{g.name}_{s}")
            for i, v in enumerate(VARIANTS)
            for g in GROUPS
            for s in range(args.seeds)
        ]
        for future in tqdm(futures, desc="ablations", unit="agent"):
            variant, group, scores = future.result()
            results.setdefault((variant, group), []).append(scores)
    labels = [label for g in GROUPS for label in (t[0] for t in g.tests)]
    lines = [
        f"`{PROFILE}` agent, {args.seeds} seeds, % of perfect foresight out of sample",
        "",
        "| variant | " + " | ".join(labels) + " | mean |",
        "|---|" + "---|" * (len(labels) + 1),
    ]
    for variant in VARIANTS:
        cells, means = [], []
        for group in GROUPS:
            per_seed = results[(variant, group.name)]
            for k in range(len(group.tests)):
                values = [scores[k] for scores in per_seed]
                means.append(statistics.mean(values))
                spread = statistics.stdev(values) if len(values) > 1 else 0.0
                cells.append(f"{means[-1]:.1f} ± {spread:.1f}")
        lines.append(f"| {variant} | " + " | ".join(cells) + f" | {statistics.mean(means):.1f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "ablations.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
