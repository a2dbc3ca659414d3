"""Out-of-sample agent benchmark: every agent, the paper protocol, every baseline, the optimum.

Splits (time-ordered within a series, plus cross-series; the test hours are never seen):

- real-time group: train on PJM-RTO real-time 2016 Jan–Aug, choose the checkpoint on Sep–Oct,
  score on Nov–Dec 2016 and on ComEd's own real-time prices Jun–Jul 2024 (with PJM's COMED
  day-ahead prices as the day-ahead feature);
- day-ahead group: train on PJM-RTO day-ahead 2016 Jan–Aug, choose on Sep–Oct, score on
  Nov–Dec 2016, PJM-RTO 2017, ComEd 2019 and COMED Jun–Sep 2025.

Agents (profiles, see controller/core/profiles.py), each over several seeds: `paper-sb3` (the
paper protocol on stock SB3 — also the speed reference), `paper` (the same protocol on the
fast trainer), `hist` (history only, scaled, plan hint on a 7-day median forecast), `da-nohint`
(day-ahead features, plain DQN) and `da` (day-ahead features and plan hint). `--realism` adds
the lossy battery (90 % round trip, 1 ¢/kWh cycle cost): `da-lossy` against the baselines.

    python benchmarks/agents.py [--seeds 3] [--jobs 2] [--steps 200000] [--realism]

Prints the tables and writes benchmarks/results/agents.{md,json}. Measure; do not tune to it.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from tqdm import tqdm

from controller.core.baselines import baseline_rollouts
from controller.core.market import Period
from controller.core.observation import ObservationBuilder
from controller.core.observation_table import build_table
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
AGENTS = ("paper-sb3", "paper", "hist", "da-nohint", "da")
BASELINES = ("idle", "threshold", "persistence_mpc", "median7_mpc", "day_ahead_mpc")


def _train_job(agent: str, group: Group, seed: int, steps: int, out: Path) -> tuple[str, float]:
    train, validation, _ = group_periods(group)
    if agent == "paper-sb3":
        seconds = train_vanilla_sb3(AgentRun("paper", train, validation, seed, steps), out)
        return str(out), seconds
    started = time.monotonic()
    train_agent(AgentRun(agent, train, validation, seed, steps), out)
    return str(out), time.monotonic() - started


def _profile(agent: str) -> str:
    return "paper" if agent == "paper-sb3" else agent


def _agent_usd(bundle: Path, agent: str, period: Period, cache: dict[Any, Any]) -> float:
    profile = get_profile(_profile(agent))
    key = (period.label, profile.name)
    if key not in cache:
        builder = ObservationBuilder(profile.observation, profile.battery)
        cache[key] = build_table(period, builder)
    q_network = load_q_network(bundle, profile)
    return greedy_reward_cents(q_network, period, profile, cache[key]) / 100


def _baselines_usd(period: Period, profile_name: str) -> dict[str, float]:
    battery = get_profile(profile_name).battery
    market = period.market
    found = baseline_rollouts(
        battery, market.prices, market.day_ahead, period.first_index, period.last_index
    )
    return {name: result.profit_usd for name, result in found.items()}


def _mean_spread(values: list[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{statistics.mean(values):.1f} ± {statistics.stdev(values):.1f}"


def run_group(
    group: Group, agents: tuple[str, ...], seeds: int, results: dict[str, Any], battery: str
) -> list[str]:
    """Score trained bundles and baselines of one group; returns Markdown table lines."""
    _, _, tests = group_periods(group)
    cache: dict[Any, Any] = {}
    header = ["test period", "optimum $", *BASELINES, *agents]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for period in tests:
        optimum = optimum_cents(period, get_profile(battery)) / 100
        baselines = _baselines_usd(period, battery)
        row = [period.label, f"{optimum:.2f}"]
        row += [f"{100 * baselines[b] / optimum:.1f}" if b in baselines else "—" for b in BASELINES]
        entry: dict[str, Any] = {"optimum_usd": optimum, "baselines_usd": baselines, "agents": {}}
        for agent in agents:
            pcts = []
            profits = []
            for seed in range(seeds):
                out = _bundle_dir(group, agent, seed)
                usd = _agent_usd(out, agent, period, cache)
                profits.append(usd)
                pcts.append(100 * usd / optimum)
            entry["agents"][agent] = {"profit_usd": profits, "pct_of_optimum": pcts}
            row.append(_mean_spread(pcts))
        results.setdefault(group.name, {})[period.label] = entry
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _bundle_dir(group: Group, agent: str, seed: int) -> Path:
    return RESULTS / "agents_models" / group.name / f"{agent}_s{seed}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3, help="seeds per agent (mean ± sd)")
    parser.add_argument("--jobs", type=int, default=2, help="agents trained in parallel")
    parser.add_argument("--steps", type=int, default=200_000, help="environment steps per agent")
    parser.add_argument("--agents", default=",".join(AGENTS), help="comma-separated agents")
    parser.add_argument("--realism", action="store_true", help="also the lossy battery")
    parser.add_argument("--reuse", action="store_true", help="score bundles already trained")
    args = parser.parse_args()
    if not markets.available():
        raise SystemExit("the shared price data is missing; set RTP_BATTERY_DATA_DIR")
    agents = tuple(args.agents.split(","))
    jobs = [(a, g, s) for g in GROUPS for a in agents for s in range(args.seeds)]
    if args.realism:
        jobs += [("da-lossy", g, s) for g in GROUPS for s in range(args.seeds)]
    wall: dict[str, list[float]] = {}
    started = time.monotonic()
    if not args.reuse:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            futures = {
                pool.submit(_train_job, a, g, s, args.steps, _bundle_dir(g, a, s)): a
                for a, g, s in jobs
            }
            for future in tqdm(as_completed(futures), total=len(futures), desc="agents"):
                _, seconds = future.result()
                wall.setdefault(futures[future], []).append(seconds)
    total_wall = time.monotonic() - started
    results: dict[str, Any] = {"steps": args.steps, "seeds": args.seeds, "train_wall_s": wall}
    out_lines = [f"steps per agent: {args.steps}; seeds: {args.seeds}; % of perfect foresight", ""]
    for group in GROUPS:
        out_lines += [f"### {group.name} group (trained on {group.market} Jan–Aug)", ""]
        out_lines += run_group(group, agents, args.seeds, results, "paper")
        out_lines.append("")
    if args.realism:
        realism = "### realism: lossy battery (90 % round trip, 1 ¢/kWh cycle cost, 10 % reserve)"
        out_lines += [realism, ""]
        for group in GROUPS:
            out_lines += run_group(group, ("da-lossy",), args.seeds, results, "lossy")
            out_lines.append("")
    if wall:
        out_lines += ["| agent | training wall time per agent (s) |", "|---|---|"]
        out_lines += [f"| {a} | {_mean_spread(v)} |" for a, v in wall.items()]
        out_lines += ["", f"all training, {args.jobs} jobs in parallel: {total_wall:.0f} s"]
    text = "\n".join(out_lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "agents.md").write_text(text, encoding="utf-8")
    (RESULTS / "agents.json").write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
