"""Intra-hour control on ComEd's real 5-minute prints: baselines, nowcasts and 5-minute agents.

Data: ComEd's 5-minute prints (../shared raw export, imported by the product's own code) with
PJM's COMED-zone day-ahead prices, Jun–Jul 2024 — the only real prints with day-ahead prices.
Splits, time-ordered by Chicago day (decisions see 48 hours of history before each period):

- train: Jun 1–20 (what agents learn on and what fitted rules are fitted on);
- validation: Jun 21–30 (checkpoints and the choice among ideas; never the test);
- test: Jul 1–15 and Jul 16–31, each scored once per idea.

Every figure is profit in $ (cash at each hour's billed mean + stored energy at the last
price) and % of **hourly perfect foresight** on the slot battery (the bound of any intra-hour
policy). The timing model is core/slots.py's: latency 1 = the default (a print is known 300 s
after its interval ends, decisions 30 s into the slot), latency 0 = known at once.

Rows: the hourly baselines and the hourly `da` agent (models/da-hourly), held for each hour;
the bundled 5-minute models (models/da5-fit: the `da5-fit` profile, whose hint is the rounded
`nowcast_fit` below, and models/default, the default `make default-model` trains — both on the
same train and validation days; `--bundled-only` scores them again into the saved results);
`nowcast_mpc` (rest of the hour = last print, or its mean with the day-ahead price) at latency
0 and 1; `nowcast_fit`, the nowcast fitted to the decision on the train days (the last print's
weight and the carry of the deviation into later hours, chosen by profit); and the `da5` agent
ideas, each over seeds (mean ± sd). `--lossy` adds the lossy battery (no 5-minute agent: its
835 slot levels make a 3 GB table — see docs/RESEARCH.md).

    python benchmarks/intra_hour.py [--seeds 3] [--steps 300000] [--jobs 2] [--lossy]

Prints the tables and writes benchmarks/results/intra_hour.{md,json}.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from controller.core.baselines import mpc
from controller.core.battery import BatterySpec
from controller.core.forecasts import median7_forecast
from controller.core.intra_hour import (
    IntraHourMarket,
    SlotDecideFn,
    slot_perfect_foresight,
    slot_rollout,
)
from controller.core.nowcast import held_hourly, hourly_day_ahead_mpc, nowcast_mpc
from controller.core.profiles import PROFILES, DqnSettings, get_profile
from controller.core.slot_observation import DA5_OBSERVATION, SlotObservationBuilder
from controller.core.slots import SlotTiming
from controller.model.bundle import read_manifest
from simulator.evaluation.print_market import load_market, periods
from simulator.shared_data import REPO_ROOT
from simulator.training.agents import load_q_network
from simulator.training.fast_dqn import greedy_actions
from simulator.training.nowcast_fit import fit_nowcast
from simulator.training.policy_rollout import policy_decide_fn
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.training.slot_table import SlotTable, slot_policy_decide

RESULTS = REPO_ROOT / "benchmarks" / "results"
BUNDLED_5MIN = (REPO_ROOT / "models" / "da5-fit", REPO_ROOT / "models" / "default")
LATENCY = {0: SlotTiming(publication_delay_s=0), 1: SlotTiming()}
HOUR_S = 3600


def baseline_policies(
    market: IntraHourMarket, spec: BatterySpec, fitted: tuple[float, tuple[float, ...]]
) -> dict[str, tuple[Callable[[], SlotDecideFn], int]]:
    """Name → (policy factory, latency in prints)."""
    policies: dict[str, tuple[Callable[[], SlotDecideFn], int]] = {
        "median7_mpc (hourly)": (
            lambda: held_hourly(mpc(spec, median7_forecast), market),
            1,
        ),
        "day_ahead_mpc (hourly)": (lambda: hourly_day_ahead_mpc(spec, market), 1),
    }
    for latency in (0, 1):
        for estimate in ("last", "last_day_ahead"):
            policies[f"nowcast_mpc {estimate} L{latency}"] = (
                lambda e=estimate: nowcast_mpc(spec, e),  # type: ignore[misc]
                latency,
            )
    weight, carry = fitted
    policies["nowcast_fit L1"] = (lambda: nowcast_mpc(spec, weight, carry), 1)
    return policies


def hourly_agent(market: IntraHourMarket) -> SlotDecideFn:
    """The bundled hourly `da` agent (models/da-hourly), held for each hour."""
    from controller.core.market import Market

    profile = get_profile("da")
    policy = load_q_network(REPO_ROOT / "models" / "da-hourly", profile)
    hourly_market = Market(market.hourly_series(), market.day_ahead)
    return held_hourly(policy_decide_fn(policy, profile, hourly_market), market)


def bundled_rows(
    market: IntraHourMarket, split: dict[str, tuple[int, int]]
) -> dict[str, dict[str, float]]:
    """The bundled models on the scored periods: the hourly `da` agent (models/da-hourly),
    held for each hour, and the 5-minute bundles (models/da5-fit, models/default)."""
    policies = {"da agent (hourly, models/da-hourly)": hourly_agent(market)}
    for bundle in BUNDLED_5MIN:
        profile = get_profile(read_manifest(bundle).profile)
        assert profile.slot_observation is not None
        policy = load_q_network(bundle, profile)
        builder = SlotObservationBuilder(
            profile.slot_observation, profile.battery, deviation_model=policy.deviation_model
        )
        name = f"bundled {profile.name} (models/{bundle.name})"
        policies[name] = slot_policy_decide(builder, policy.forward)
    spec = get_profile("da5").battery
    return {
        name: {
            label: slot_rollout(market, spec, policy, *hours).profit_usd
            for label, hours in split.items()
            if not label.startswith("train")
        }
        for name, policy in policies.items()
    }


@dataclasses.dataclass(frozen=True)
class Idea:
    """One way to train a 5-minute agent: a profile variant and trainer settings."""

    name: str
    what: str
    settings: DqnSettings
    fitted_hint: bool = False
    synthetic_days: int = 0
    """Synthetic days (simulator/world/synthetic.py) trained on before the real train days."""


IDEAS = (
    Idea("da5", "nowcast hint (last_day_ahead), 1-step, gamma 0.995", DqnSettings(gamma=0.995)),
    Idea(
        "da5 n12",
        "same, 12-step returns (a spike's hour in one target)",
        DqnSettings(gamma=0.995, n_step=12),
    ),
    Idea(
        "da5 fit-hint",
        "hint from nowcast_fit (weight and carry fitted on train)",
        DqnSettings(gamma=0.995),
        fitted_hint=True,
    ),
    Idea(
        "da5 n12 +synth",
        "12-step, 60 synthetic days (fitted spikes) before the real train days",
        DqnSettings(gamma=0.995, n_step=12),
        synthetic_days=60,
    ),
)
SYNTHETIC_SEED = 11


def _train_and_score(
    idea: Idea,
    seed: int,
    steps: int,
    fitted: tuple[float, tuple[float, ...]],
    out: Path,
) -> dict[str, Any]:
    """One seed of one idea: train on train, checkpoint on validation, score every period."""
    import controller.core.profiles as profiles_module

    market = load_market()
    split = periods(market)
    observation = DA5_OBSERVATION
    if idea.fitted_hint:
        observation = dataclasses.replace(
            DA5_OBSERVATION, version="da5-fit-v1", hint_estimate=fitted[0], hint_carry=fitted[1]
        )
    profile = dataclasses.replace(
        PROFILES["da5"], name=f"da5-{idea.name}", slot_observation=observation
    )
    profiles_module.PROFILES[profile.name] = profile  # this worker's own registry
    run = SlotAgentRun(
        profile.name,
        market,
        split["train Jun 1–20"],
        split["validation Jun 21–30"],
        seed,
        steps,
        settings=idea.settings,
    )
    started = time.monotonic()
    tables = None
    if idea.synthetic_days:
        tables = (_with_synthetic(run, idea.synthetic_days), run.table(run.validation_hours))
    manifest = train_slot_agent(run, out, tables)
    train_s = time.monotonic() - started
    policy = load_q_network(out, profile)
    scores = {}
    for label, hours in split.items():
        if label.startswith("train"):
            continue
        table = run.table(hours)
        scores[label] = table.greedy_states(greedy_actions(policy, table))[1] / 100
    return {
        "idea": idea.name,
        "seed": seed,
        "usd": scores,
        "train_s": train_s,
        "best_step": manifest.evaluation["best_step"],
    }


def _with_synthetic(run: SlotAgentRun, days: int) -> SlotTable:
    """The synthetic days' slot table, then the real train days' (one episode, in that order:
    the single transition across the seam is the only one that is not a real one)."""
    from simulator.world.synthetic import synthetic_day_ahead, synthetic_prints

    start = run.market.start_utc - (days + 2) * 24 * HOUR_S
    hours = (days + 2) * 24
    synthetic = IntraHourMarket.from_prints(
        synthetic_prints(start, hours, SYNTHETIC_SEED), synthetic_day_ahead(start, hours + 48)
    )
    fake = dataclasses.replace(
        run, market=synthetic, train_hours=(48, hours), validation_hours=(0, 1)
    )
    first, real = fake.table(fake.train_hours), run.table(run.train_hours)
    return dataclasses.replace(
        real,
        rows=np.concatenate([first.rows, real.rows]),
        rewards_cents=np.concatenate([first.rewards_cents, real.rewards_cents]),
    )


def _pct(usd: float, optimum_usd: float) -> float:
    return 100.0 * usd / optimum_usd


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--lossy", action="store_true", help="add the lossy battery")
    parser.add_argument("--no-agents", action="store_true", help="baselines only")
    parser.add_argument(
        "--ideas",
        nargs="+",
        help="train only these agent ideas and merge them into the existing results "
        "(benchmarks/results/intra_hour.json; its baselines are kept)",
    )
    parser.add_argument(
        "--bundled-only",
        action="store_true",
        help="only score the bundled models again and merge them into the saved results",
    )
    parser.add_argument(
        "--plot-only",
        action="store_true",
        help="only draw results/intra_hour_day.png (the spikiest test day) and stop",
    )
    args = parser.parse_args()

    market = load_market()
    split = periods(market)
    if args.plot_only:
        _plot_day(market, split)
        return
    if args.ideas or args.bundled_only:
        _merge_ideas(args, market, split)
        return
    scored = [label for label in split if not label.startswith("train")]
    batteries = {"paper": get_profile("da5").battery}
    if args.lossy:
        batteries["lossy"] = get_profile("da5-lossy").battery
    report: dict[str, Any] = {"periods": {k: list(v) for k, v in split.items()}, "batteries": {}}
    fitted_paper: tuple[float, tuple[float, ...]] = (0.5, ())
    for battery_name, spec in batteries.items():
        started = time.monotonic()
        weight, carry, grid = fit_nowcast(market, spec, split["train Jun 1–20"])
        if battery_name == "paper":
            fitted_paper = (weight, carry)
        optimum = {
            label: slot_perfect_foresight(market, spec, *split[label]).value_usd for label in scored
        }
        rows: dict[str, dict[str, float]] = {}
        for name, (factory, latency) in baseline_policies(market, spec, (weight, carry)).items():
            rows[name] = {
                label: slot_rollout(
                    market, spec, factory(), *split[label], LATENCY[latency]
                ).profit_usd
                for label in scored
            }
        if battery_name == "paper":
            rows |= bundled_rows(market, split)
        report["batteries"][battery_name] = {
            "optimum_usd": optimum,
            "rows_usd": rows,
            "nowcast_fit": {"weight": weight, "carry": list(carry), "grid": grid},
            "seconds": time.monotonic() - started,
        }
        print(f"{battery_name}: baselines in {time.monotonic() - started:.0f} s", flush=True)

    if not args.no_agents:
        report["agents"] = _run_agents(args, fitted_paper)
    _write(report, args)


def _plot_day(market: IntraHourMarket, split: dict[str, tuple[int, int]]) -> None:
    """The spikiest test day: the hourly planner against the nowcasts, slot by slot."""
    from simulator.evaluation.intra_hour_plot import day_plot, spikiest_day

    spec = get_profile("da5").battery
    first, last = split["test Jul 1–15"][0], split["test Jul 16–31"][1]
    weight, carry, _ = fit_nowcast(market, spec, split["train Jun 1–20"])
    policies = {
        "day_ahead_mpc (hourly)": hourly_day_ahead_mpc(spec, market),
        "nowcast_mpc last_day_ahead": nowcast_mpc(spec),
        "nowcast_fit": nowcast_mpc(spec, weight, carry),
    }
    rollouts = {name: slot_rollout(market, spec, d, first, last) for name, d in policies.items()}
    path = day_plot(
        market, rollouts, spikiest_day(market, first, last), RESULTS / "intra_hour_day.png"
    )
    print(f"wrote {path}")


def _merge_ideas(
    args: argparse.Namespace, market: IntraHourMarket, split: dict[str, tuple[int, int]]
) -> None:
    """Run some ideas again (or new ones) and merge them into the saved report."""
    ideas = set(args.ideas or ())
    unknown = ideas - {idea.name for idea in IDEAS}
    if unknown:
        raise SystemExit(f"unknown ideas {sorted(unknown)}; known: {[i.name for i in IDEAS]}")
    report = json.loads((RESULTS / "intra_hour.json").read_text())
    fit = report["batteries"]["paper"]["nowcast_fit"]
    fitted = (float(fit["weight"]), tuple(fit["carry"]))
    kept = [r for r in report.get("agents", []) if r["idea"] not in ideas]
    report["agents"] = kept + (_run_agents(args, fitted, ideas) if ideas else [])
    rows = report["batteries"]["paper"]["rows_usd"]
    for name in [n for n in rows if n.startswith("bundled")]:
        del rows[name]  # a bundle that moved is not kept under its old name
    rows |= bundled_rows(market, split)  # cheap: always fresh
    _write(report, args)


def _run_agents(
    args: argparse.Namespace,
    fitted: tuple[float, tuple[float, ...]],
    only: set[str] | None = None,
) -> list[dict[str, Any]]:
    ideas = [idea for idea in IDEAS if only is None or idea.name in only]
    jobs = [(idea, seed) for idea in ideas for seed in range(args.seeds)]
    results = []
    with tempfile.TemporaryDirectory() as scratch, ProcessPoolExecutor(args.jobs) as pool:
        futures = [
            pool.submit(
                _train_and_score,
                idea,
                seed,
                args.steps,
                fitted,
                Path(scratch) / f"{idea.name.replace(' ', '_')}_{seed}",
            )
            for idea, seed in jobs
        ]
        for future in futures:
            result = future.result()
            print(f"agent {result['idea']} seed {result['seed']}: {result['usd']}", flush=True)
            results.append(result)
    return results


def _cell(values: list[float]) -> str:
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{statistics.mean(values):.1f} ± {statistics.stdev(values):.1f}"


def _write(report: dict[str, Any], args: argparse.Namespace) -> None:
    lines = [
        f"5-minute control, ComEd prints Jun–Jul 2024; % of hourly perfect foresight "
        f"(agents: {args.seeds} seeds × {args.steps} steps, mean ± sd)",
        "",
    ]
    for battery_name, block in report["batteries"].items():
        optimum = block["optimum_usd"]
        labels = list(optimum)
        lines += [f"### {battery_name} battery", ""]
        lines += ["| policy | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
        lines.append(
            "| hourly perfect foresight $ | "
            + " | ".join(f"{optimum[k]:.2f}" for k in labels)
            + " |"
        )
        for name, usd in block["rows_usd"].items():
            cells = [f"{_pct(usd[k], optimum[k]):.1f} (${usd[k]:.2f})" for k in labels]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        if battery_name == "paper":
            for idea in IDEAS:
                runs = [r for r in report.get("agents", []) if r["idea"] == idea.name]
                if not runs:
                    continue
                cells = [_cell([_pct(r["usd"][k], optimum[k]) for r in runs]) for k in labels]
                lines.append(f"| agent {idea.name} | " + " | ".join(cells) + " |")
        fit = block["nowcast_fit"]
        carry = ", ".join(f"{c:.2f}" for c in fit["carry"]) or "none"
        lines += [
            "",
            f"nowcast_fit (fitted on train by profit): last-print weight {fit['weight']}, "
            f"carry {carry}",
            "",
        ]
    if report.get("agents"):
        lines += ["| idea | what | best step (per seed) | train s |", "|---|---|---|---|"]
        for idea in IDEAS:
            runs = [r for r in report["agents"] if r["idea"] == idea.name]
            steps = ", ".join(str(r["best_step"]) for r in runs)
            seconds = statistics.mean(r["train_s"] for r in runs)
            lines.append(f"| {idea.name} | {idea.what} | {steps} | {seconds:.0f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "intra_hour.md").write_text(text)
    (RESULTS / "intra_hour.json").write_text(json.dumps(report, indent=1) + "\n")


if __name__ == "__main__":
    main()
