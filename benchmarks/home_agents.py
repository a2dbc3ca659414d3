"""The 5-minute agent behind the meter (`da5-home`) against the planners on the same home.

The home: the synthetic household (simulator/world/household.py, `DEFAULT_HOUSEHOLD`, seed 0,
metered every 5 minutes), the paper battery, export "none" and grid charging (the `da5-home`
profile: a Powerwall that covers the home's load and exports nothing). The prices: ComEd's real
5-minute prints of Jun–Jul 2024 with PJM's COMED-zone day-ahead prices
(simulator/evaluation/print_market.py) on the benchmarks' splits: train Jun 1–20, checkpoints on
validation Jun 21–30, each bundle scored once on the test halves Jul 1–15 and Jul 16–31.

Rows, each in $ (marked to market, as every table of docs/RESEARCH.md) and % of the home's
perfect foresight on that period (the exact home DP, knowing every print's hour and every
interval's load): the home `nowcast_mpc` (the agent's plan hint; the untrained agent is it
exactly), the day-ahead planner, `da5-home` per seed (mean ± sd), and — next to them, the
arbitrage profile on the same home — the bundled default `models/default` (`da5-model`, trained
for a battery with nothing behind the meter) driven through the same home battery.

    OPENBLAS_NUM_THREADS=1 python benchmarks/home_agents.py
    OPENBLAS_NUM_THREADS=1 python benchmarks/home_agents.py --promote models/da5-home
    OPENBLAS_NUM_THREADS=1 python benchmarks/home_agents.py --profile da5-home-sdp

Writes benchmarks/results/home_agents.md and .json (bundles under benchmarks/results/
home_agents/, not committed); `--promote DIR` copies the seed with the highest validation
profit (the rule `choose_default` of benchmarks/model_agents.py, fixed before these scores).
`--profile da5-home-sdp` trains the agent whose hint is the home `sdp_mpc` on the deviation
model fitted on the training days (Jun 1–20) and adds that planner's row; it writes
home_agents_sdp.md and .json (bundles under home_agents_sdp/).
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from controller.core.home import HomeBattery
from controller.core.home_nowcast import HomeNowcastRule
from controller.core.home_planners import DayAheadHomePlanner, home_perfect_foresight
from controller.core.home_rollout import HomeMarket, StepDecideFn, home_rollout
from controller.core.home_sdp import HomeSdpRule
from controller.core.profiles import get_profile
from controller.core.slot_observation import SlotObservationBuilder
from controller.model.loader import Sb3DqnPolicy
from simulator.evaluation.print_market import load_market, periods
from simulator.training.home_table import home_policy_decide
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.world.household import DEFAULT_HOUSEHOLD, synthesize_household

RESULTS = Path(__file__).parent / "results"
PROFILES = {"da5-home": "home_agents", "da5-home-sdp": "home_agents_sdp"}
"""Each agent's results stem (the .md, the .json and the bundles' directory)."""
TESTS = ("test Jul 1–15", "test Jul 16–31")
WEEK_S = 7 * 86_400


def _run(profile: str, seed: int, steps: int, eval_every: int) -> SlotAgentRun:
    market = load_market()
    split = periods(market)
    load = synthesize_household(
        market.start_utc - WEEK_S, market.hour_start_utc(market.hours), DEFAULT_HOUSEHOLD, 0, 300
    )
    return SlotAgentRun(
        profile,
        market,
        split["train Jun 1–20"],
        split["validation Jun 21–30"],
        seed,
        steps,
        eval_every,
        home_load=load,
    )


def _battery() -> HomeBattery:
    profile = get_profile("da5-home")  # both agents' battery and rules
    assert profile.home is not None
    return HomeBattery(profile.battery, profile.home, profile.cadence)


def _rules(run: SlotAgentRun, hours: tuple[int, int]) -> dict[str, StepDecideFn]:
    """The planners on the home market of those hours (fresh: they keep plans)."""
    market, history = run.home_market(hours)
    battery = _battery()
    profile = run.profile_spec
    assert profile.slot_observation is not None and run.market.day_ahead is not None
    estimate = profile.slot_observation.hint_estimate
    default = Sb3DqnPolicy.load(Path("models/default"), get_profile("da5-model"))
    arbitrage = get_profile("da5-model")
    assert arbitrage.slot_observation is not None
    builder = SlotObservationBuilder(
        arbitrage.slot_observation, arbitrage.battery, arbitrage.cadence
    )
    planners: dict[str, StepDecideFn] = {}
    if run.fitted_model is not None:  # the sdp-hinted agent: its hint's row first
        planners["home sdp_mpc, fit Jun 1–20 (the hint)"] = HomeSdpRule(
            battery, run.market, market, hours[0], run.fitted_model, history_net_kwh=history
        )
    nowcast = "home nowcast_mpc" + (" (the hint)" if run.fitted_model is None else "")
    return planners | {
        nowcast: HomeNowcastRule(
            battery, run.market, market, hours[0], estimate, history_net_kwh=history
        ),
        "day-ahead planner": DayAheadHomePlanner(battery, market, run.market.day_ahead, history),
        "models/default (da5-model, arbitrage-trained)": _arbitrage_decide(
            builder, default, run, market, hours[0]
        ),
    }


def _arbitrage_decide(
    builder: SlotObservationBuilder,
    policy: Sb3DqnPolicy,
    run: SlotAgentRun,
    market: HomeMarket,
    first_hour: int,
) -> StepDecideFn:
    """An arbitrage policy in the home: it decides on prices and charge alone; the home
    battery carries out only what the owner's rules allow."""
    from controller.core.home_nowcast import slot_view_at
    from controller.core.slots import DEFAULT_TIMING

    view = slot_view_at(run.market, first_hour, 12, DEFAULT_TIMING)

    def decide(step: int, charge_kwh: float) -> int:
        slot_view = view(step)
        if slot_view.prints_stale():
            return 0
        row = builder.build_levels(slot_view, np.array([charge_kwh]))
        return int(np.argmax(policy.forward(row)[0]))

    return decide


def _score(run: SlotAgentRun, hours: tuple[int, int], decide: StepDecideFn) -> float:
    market, _ = run.home_market(hours)
    return home_rollout(_battery(), market, decide).profit_cents / 100


def _optimum(run: SlotAgentRun, hours: tuple[int, int]) -> float:
    market, _ = run.home_market(hours)
    return home_perfect_foresight(_battery(), market).value_cents / 100


def train_seeds(
    profile: str, seeds: list[int], steps: int, eval_every: int
) -> list[dict[str, Any]]:
    """Train each seed (tables built once), score it once on each test half."""
    base = _run(profile, seeds[0], steps, eval_every)
    tables = (base.training_table(progress=True), base.table(base.validation_hours, True))
    split = periods(base.market)
    rows = []
    for seed in seeds:
        run = _run(profile, seed, steps, eval_every)
        out = RESULTS / PROFILES[profile] / f"seed{seed}"
        started = time.perf_counter()
        manifest = train_slot_agent(run, out, tables, progress=True)
        policy = Sb3DqnPolicy.load(out, run.profile_spec)
        scores = {}
        for label in TESTS:
            market, history = run.home_market(split[label])
            decide = home_policy_decide(
                run.builder(), policy.forward, run.market, market, split[label][0], history
            )
            scores[label] = home_rollout(_battery(), market, decide).profit_cents / 100
        rows.append(
            {
                "seed": seed,
                "validation_usd": manifest.evaluation["best_validation_usd"],
                "best_step": manifest.evaluation["best_step"],
                "test_usd": scores,
                "train_s": time.perf_counter() - started,
            }
        )
    return rows


def write_table(profile: str, agents: list[dict[str, Any]], steps: int) -> str:
    """The markdown table (and the JSON beside it)."""
    run = _run(profile, 0, steps, 1)
    split = periods(run.market)
    optimum = {label: _optimum(run, split[label]) for label in TESTS}
    head = ["policy", *TESTS]
    lines = [__doc__.split("\n\n    OPENBLAS")[0], "", f"Agent: `{profile}`.", ""]
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "---|" * len(head))
    lines.append("| perfect foresight | " + " | ".join(f"${optimum[t]:.2f}" for t in TESTS) + " |")
    references: dict[str, dict[str, float]] = {}
    for label in TESTS:
        for name, decide in _rules(run, split[label]).items():
            references.setdefault(name, {})[label] = _score(run, split[label], decide)
    for name, scores in references.items():
        cells = [f"${scores[t]:.2f} ({100 * scores[t] / optimum[t]:.1f} %)" for t in TESTS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    cells = []
    for label in TESTS:
        pct = [100 * a["test_usd"][label] / optimum[label] for a in agents]
        spread = statistics.stdev(pct) if len(pct) > 1 else 0.0
        cells.append(f"{statistics.mean(pct):.1f} ± {spread:.1f} %")
    lines.append(f"| {profile}, {len(agents)} seeds, {steps:,} steps | " + " | ".join(cells) + " |")
    lines += ["", "| seed | validation | best step | " + " | ".join(TESTS) + " | train s |"]
    lines.append("|---|---|---|" + "---|" * len(TESTS) + "---|")
    for a in agents:
        tests = " | ".join(f"${a['test_usd'][t]:.2f}" for t in TESTS)
        lines.append(
            f"| {a['seed']} | ${a['validation_usd']:.2f} | {a['best_step']:,} | {tests} | "
            f"{a['train_s']:.0f} |"
        )
    text = "\n".join(lines) + "\n"
    stem = PROFILES[profile]
    (RESULTS / f"{stem}.md").write_text(text, encoding="utf-8")
    report = {"optimum": optimum, "references": references, "agents": agents, "steps": steps}
    (RESULTS / f"{stem}.json").write_text(json.dumps(report, indent=2) + "\n")
    return text


def promote(profile: str, target: Path) -> str:
    """Copy the seed with the highest validation profit to `target`."""
    stem = PROFILES[profile]
    report = json.loads((RESULTS / f"{stem}.json").read_text(encoding="utf-8"))
    best = max(report["agents"], key=lambda a: a["validation_usd"])
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(RESULTS / stem / f"seed{best['seed']}", target)
    return f"promoted seed {best['seed']} (validation ${best['validation_usd']:.2f}) to {target}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=150_000)
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--promote", type=Path, help="copy the chosen seed's bundle here")
    parser.add_argument(
        "--profile", choices=sorted(PROFILES), default="da5-home", help="the agent to train"
    )
    args = parser.parse_args()
    if args.promote:
        print(promote(args.profile, args.promote))
        return
    agents = train_seeds(args.profile, args.seeds, args.steps, args.eval_every)
    print(write_table(args.profile, agents, args.steps))


if __name__ == "__main__":
    main()
