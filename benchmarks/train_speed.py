"""Training speed: the paper protocol on stock SB3 vs the fast trainer, side by side.

Same algorithm and budget for both (SB3 DQN defaults, lr 1e-4, 200,000 environment steps,
49,975 gradient updates, greedy evaluation every 10,000 steps, best validation checkpoint kept),
same splits and seeds (simulator/evaluation/splits.py). Each agent is timed alone on one core
(jobs=1), then the fast agents are trained again two at a time (jobs=2) for the protocol's
wall clock.
Quality is the out-of-sample % of perfect foresight on every test period of the group.

    python benchmarks/train_speed.py [--seeds 2] [--steps 200000]

Writes benchmarks/results/train_speed.md. Run it on an idle machine.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from controller.core.profiles import get_profile
from simulator.evaluation import markets
from simulator.evaluation.splits import GROUPS, Group, group_periods
from simulator.shared_data import REPO_ROOT
from simulator.training.agents import (
    AgentRun,
    greedy_reward_cents,
    load_q_network,
    optimum_cents,
    train_agent,
    train_vanilla_sb3,
)

RESULTS = REPO_ROOT / "benchmarks" / "results"
PAPER = get_profile("paper")


def _train(trainer: str, group: Group, seed: int, steps: int, out: Path) -> float:
    train, validation, _ = group_periods(group)
    run = AgentRun("paper", train, validation, seed, steps)
    started = time.monotonic()
    if trainer == "sb3":
        train_vanilla_sb3(run, out)
    else:
        train_agent(run, out)
    return time.monotonic() - started


def _score(out: Path, group: Group) -> list[float]:
    q_network = load_q_network(out, PAPER)
    return [
        100 * greedy_reward_cents(q_network, period, PAPER) / optimum_cents(period, PAPER)
        for period in group_periods(group)[2]
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=200_000)
    args = parser.parse_args()
    if not markets.available():
        raise SystemExit("the shared price data is missing; set RTP_BATTERY_DATA_DIR")
    runs = [(g, s) for g in GROUPS for s in range(args.seeds)]
    seconds: dict[str, list[float]] = {"sb3": [], "fast": []}
    quality: dict[str, list[float]] = {"sb3": [], "fast": []}
    with tempfile.TemporaryDirectory() as scratch:
        for trainer in ("sb3", "fast"):
            for group, seed in runs:
                out = Path(scratch) / trainer / f"{group.name}_{seed}"
                seconds[trainer].append(_train(trainer, group, seed, args.steps, out))
                quality[trainer] += _score(out, group)
                print(f"{trainer} {group.name} seed {seed}: {seconds[trainer][-1]:.1f} s")
        started = time.monotonic()
        parallel = Path(scratch) / "parallel"
        with ProcessPoolExecutor(max_workers=2) as pool:
            futures = [
                pool.submit(_train, "fast", g, s, args.steps, parallel / f"{g.name}_{s}")
                for g, s in runs
            ]
            for future in futures:
                future.result()
        parallel_s = time.monotonic() - started
    sb3_total, fast_total = sum(seconds["sb3"]), sum(seconds["fast"])
    lines = [
        f"paper protocol, {args.steps} steps per agent, {len(runs)} agents "
        f"({', '.join(g.name for g in GROUPS)} groups × {args.seeds} seeds)",
        "",
        "| trainer | wall s per agent (1 core) | all agents | out-of-sample % of perfect "
        "(mean ± sd over test periods × seeds) |",
        "|---|---|---|---|",
        f"| stock SB3 `DQN.learn` | {statistics.mean(seconds['sb3']):.1f} | {sb3_total:.0f} s "
        f"| {statistics.mean(quality['sb3']):.1f} ± {statistics.stdev(quality['sb3']):.1f} |",
        f"| fast (simulator/training/fast_dqn.py) | {statistics.mean(seconds['fast']):.1f} | "
        f"{fast_total:.0f} s | {statistics.mean(quality['fast']):.1f} ± "
        f"{statistics.stdev(quality['fast']):.1f} |",
        f"| fast, 2 agents in parallel | — | {parallel_s:.0f} s | (same agents) |",
        "",
        f"speed-up per agent: {sb3_total / fast_total:.1f}×; protocol wall clock with both "
        f"cores: {sb3_total / parallel_s:.1f}×",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "train_speed.md").write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
