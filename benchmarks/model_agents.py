"""DQNs that learn from the deviation model: trained on simulated prints, or hinted by `sdp_mpc`.

The protocol (fitted on June only, scored on July): the deviation model is fitted on ComEd's
real prints of Jun 1–20 2024 only (`select_deviation_model`, training likelihood), every
checkpoint is chosen on the real days Jun 21–30 — which neither the model nor the simulated
days have seen — and each bundle is scored once on July 1–15 and July 16–31 (never looked at
while training or choosing). Variants, 3 seeds each:

- `model`: profile `da5-model` (no plan hint), trained on `--days` days of prints the model
  simulates on the training days' day-ahead prices, resampled
  (simulator/training/model_prints.py);
- `sdp-sim`: profile `da5-sdp` (`sdp_mpc` on the same model as its hint, 12-step returns),
  trained on the simulated days;
- `sdp-real`: `da5-sdp` fine-tuned on the real prints of Jun 1–20.

Each variant writes `benchmarks/results/model_agents/<variant>.json` (so variants can run in
parallel processes); `--table` merges them with `sdp_mpc` and the baselines on the same
periods into `benchmarks/results/model_agents.md`. Greedy walks through the test tables score
what `rtp-battery evaluate`'s slot rollouts score (exactly where no print is stale — a
test checks it on synthetic prints; a rollout idles on stale prints, a few cents on July).

    python benchmarks/model_agents.py --variant model --steps 600000
    python benchmarks/model_agents.py --variant sdp-sim
    python benchmarks/model_agents.py --variant sdp-real
    python benchmarks/model_agents.py --table
    python benchmarks/model_agents.py --promote models/default
    python benchmarks/model_agents.py --promote models/da5-sdp --among sdp-sim sdp-real

The bundled default is chosen by `choose_default`, a rule fixed (and committed) before any
test score existed: the bundle with the highest profit on the real validation days.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch

from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY
from controller.core.deviation_model import DeviationModel, select_deviation_model
from controller.core.intra_hour import (
    IntraHourMarket,
    SlotDecideFn,
    SlotView,
    slot_perfect_foresight,
    slot_rollout,
)
from controller.core.nowcast import nowcast_mpc
from controller.core.profiles import get_profile
from controller.core.sdp import sdp_mpc
from controller.core.slot_observation import DA5_FIT_OBSERVATION, SlotObservationBuilder
from controller.model.bundle import MANIFEST_FILE, read_manifest
from controller.model.loader import Sb3DqnPolicy
from simulator.evaluation.print_market import load_market
from simulator.shared_data import REPO_ROOT
from simulator.training.fast_dqn import greedy_actions
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.training.slot_table import SlotTable, slot_policy_decide

RESULTS = REPO_ROOT / "benchmarks" / "results"
OUT = RESULTS / "model_agents"
VARIANTS = {"model": "da5-model", "sdp-sim": "da5-sdp", "sdp-real": "da5-sdp"}
TESTS = ("Jul 1–15", "Jul 16–31")


def _hours(market: IntraHourMarket) -> dict[str, tuple[int, int]]:
    """Hour ranges: the training days (the model's fit), validation, the tests."""
    from simulator.evaluation.print_market import periods

    split = periods(market)
    return {
        "train Jun 1–20": split["train Jun 1–20"],
        "validation Jun 21–30": split["validation Jun 21–30"],
        "Jul 1–15": split["test Jul 1–15"],
        "Jul 16–31": split["test Jul 16–31"],
    }


def _run(
    variant: str,
    market: IntraHourMarket,
    model: DeviationModel,
    seed: int,
    args: argparse.Namespace,
) -> SlotAgentRun:
    hours = _hours(market)
    overrides = json.loads(args.settings) if args.settings else {}
    if "net_arch" in overrides:
        overrides["net_arch"] = tuple(overrides["net_arch"])
    settings = dataclasses.replace(get_profile(VARIANTS[variant]).training, **overrides)
    return SlotAgentRun(
        VARIANTS[variant],
        market,
        hours["train Jun 1–20"],
        hours["validation Jun 21–30"],
        seed,
        steps=args.steps,
        eval_every=args.eval_every,
        settings=settings,
        deviation_model=model,
        simulated_days=0 if variant == "sdp-real" else args.days,
    )


def _score(table: SlotTable, policy: Sb3DqnPolicy) -> float:
    """The greedy walk's profit in $ (the slot rollout's number)."""
    return table.greedy_states(greedy_actions(policy, table))[1] / 100


def train_variant(variant: str, args: argparse.Namespace) -> dict[str, Any]:
    """3 seeds of one variant: train, choose on validation, score on the tests."""
    torch.set_num_threads(1)
    market = load_market()
    hours = _hours(market)
    model, _ = select_deviation_model(market, *hours["train Jun 1–20"])
    first = _run(variant, market, model, args.seeds[0], args)
    validation = first.table(first.validation_hours, progress=True)
    tests = {label: first.table(hours[label], progress=True) for label in TESTS}
    rows = []
    for seed in args.seeds:
        run = _run(variant, market, model, seed, args)
        started = time.monotonic()
        out = OUT / f"{_name(variant, args)}-seed{seed}"
        manifest = train_slot_agent(run, out, (run.training_table(True), validation), True)
        policy = Sb3DqnPolicy.load(out, get_profile(VARIANTS[variant]))
        rows.append(
            {
                "seed": seed,
                "best_step": manifest.evaluation["best_step"],
                "validation_usd": manifest.evaluation["best_validation_usd"],
                "test_usd": {label: _score(table, policy) for label, table in tests.items()},
                "wall_s": time.monotonic() - started,
            }
        )
        print(variant, rows[-1], flush=True)
    report = {"variant": variant, "profile": VARIANTS[variant], "args": _args(args), "rows": rows}
    if args.label:  # an attempt beside the candidates: never one `choose_default` sees
        report["label"] = args.label
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{_name(variant, args)}.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def _name(variant: str, args: argparse.Namespace) -> str:
    return f"{variant}+{args.label}" if args.label else variant


def _args(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "steps": args.steps,
        "days": args.days,
        "eval_every": args.eval_every,
        "settings": json.loads(args.settings) if args.settings else {},
    }


VALIDATION = "validation Jun 21–30"
SCORED = (VALIDATION, *TESTS)


def _reference_rows(market: IntraHourMarket) -> tuple[dict[str, float], dict[str, list[float]]]:
    """Hourly perfect foresight and the planners on the validation and test periods ($)."""
    hours = _hours(market)
    model, _ = select_deviation_model(market, *hours["train Jun 1–20"])
    optimum = {
        t: slot_perfect_foresight(market, PAPER_BATTERY, *hours[t]).value_usd for t in SCORED
    }
    fit = DA5_FIT_OBSERVATION
    planners: dict[str, Callable[[], SlotDecideFn]] = {
        "nowcast_mpc last_day_ahead L1": lambda: nowcast_mpc(PAPER_BATTERY, "last_day_ahead"),
        "nowcast_fit L1 (da5-fit's hint)": lambda: nowcast_mpc(
            PAPER_BATTERY, fit.hint_estimate, fit.hint_carry
        ),
        f"sdp_mpc ({model.scheme}, λ {model.smoothing:g}, {model.transform})": lambda: sdp_mpc(
            PAPER_BATTERY, model
        ),
    }
    rows = {
        name: [slot_rollout(market, PAPER_BATTERY, factory(), *hours[t]).profit_usd for t in SCORED]
        for name, factory in planners.items()
    }
    return optimum, rows


def _cell(usd: float, optimum: float) -> str:
    return f"{100 * usd / optimum:.1f} (${usd:.2f})"


def write_table() -> str:
    """Merge the variants' JSON with the planners into model_agents.md."""
    market = load_market()
    optimum, planners = _reference_rows(market)
    total = sum(optimum[t] for t in TESTS)
    everything = [json.loads(path.read_text()) for path in sorted(OUT.glob("*.json"))]
    reports = [report for report in everything if "label" not in report]
    attempts = [report for report in everything if "label" in report]
    lines = [
        "DQNs that learn from the deviation model; model fitted on Jun 1–20 2024, checkpoints "
        "chosen on Jun 21–30, scored on July; paper battery; % of hourly perfect foresight ($)",
        "",
        "| policy | validation Jun 21–30 | Jul 1–15 | Jul 16–31 | July | best step per seed |",
        "|---|---|---|---|---|---|",
        "| hourly perfect foresight $ | "
        + " | ".join(f"{optimum[t]:.2f}" for t in SCORED)
        + f" | {total:.2f} | |",
    ]
    for name, usd in planners.items():
        cells = [_cell(u, optimum[t]) for u, t in zip(usd, SCORED, strict=True)]
        july = _cell(sum(usd[1:]), total)
        lines.append(f"| {name} | {' | '.join(cells)} | {july} | |")
    for report in reports + attempts:
        lines += _variant_lines(report, optimum)
    if reports:
        variant, seed = choose_default(reports)
        lines += ["", f"`choose_default` (highest validation profit) picks {variant} seed {seed}."]
    text = "\n".join(lines) + "\n"
    (RESULTS / "model_agents.md").write_text(text)
    return text


def _variant_lines(report: dict[str, Any], optimum: dict[str, float]) -> list[str]:
    """The variant's mean ± sd over seeds (validation: the chosen checkpoints')."""
    rows, total = report["rows"], sum(optimum[t] for t in TESTS)
    pct = {VALIDATION: [100 * r["validation_usd"] / optimum[VALIDATION] for r in rows]}
    pct |= {t: [100 * r["test_usd"][t] / optimum[t] for r in rows] for t in TESTS}
    pct["July"] = [100 * sum(r["test_usd"].values()) / total for r in rows]
    sd = {k: statistics.stdev(v) if len(v) > 1 else 0.0 for k, v in pct.items()}
    mean = " | ".join(f"{statistics.mean(v):.1f} ± {sd[k]:.1f}" for k, v in pct.items())
    steps = ", ".join(str(r["best_step"]) for r in rows)
    args = report["args"]
    how = f"{args['days']} simulated days" if report["variant"] != "sdp-real" else "real Jun 1–20"
    name = f"{report['variant']}: {report['profile']} ({how}, {args['steps']} steps)"
    if "label" in report:
        changed = ", ".join(f"{k} {v}" for k, v in args["settings"].items()) or "as above"
        name = f"attempt {report['label']}: {name}, {changed}, every {args['eval_every']}"
    return [f"| {name} | {mean} | {steps} |"]


def compare_with_planner(bundle: Path) -> str:
    """On the bundle's own July rollout: the share of slots where `sdp_mpc` on the bundle's
    deviation model (a `da5-sdp` bundle's hint) would have moved the battery otherwise, and
    both profits."""
    torch.set_num_threads(1)
    market = load_market()
    hours = _hours(market)
    profile = get_profile(read_manifest(bundle).profile)
    policy = Sb3DqnPolicy.load(bundle, profile)
    assert profile.slot_observation is not None and policy.deviation_model is not None
    builder = SlotObservationBuilder(
        profile.slot_observation, profile.battery, profile.cadence, policy.deviation_model
    )
    agent = slot_policy_decide(builder, policy.forward)
    planner = sdp_mpc(profile.battery, policy.deviation_model)
    differ: list[bool] = []

    steps = builder.nowcast.planner  # the slot battery: where each action leaves the charge

    def both(view: SlotView, charge_kwh: float) -> Action:
        action = agent(view, charge_kwh)
        level = steps.state_of(charge_kwh)
        moves = steps.next_state[level]  # an action that cannot move (full, empty) is idle
        differ.append(bool(moves[action] != moves[planner(view, charge_kwh)]))
        return Action(action)

    first, last = hours["Jul 1–15"][0], hours["Jul 16–31"][1]
    usd = slot_rollout(market, profile.battery, both, first, last).profit_usd
    alone = slot_rollout(
        market, profile.battery, sdp_mpc(profile.battery, policy.deviation_model), first, last
    ).profit_usd
    share = 100 * sum(differ) / len(differ)
    return (
        f"{bundle}: on its own July rollout ({len(differ)} slots) it moves the battery "
        f"otherwise than sdp_mpc on its model would on {share:.1f} % of the slots; July "
        f"${usd:.2f} against sdp_mpc's ${alone:.2f} ({usd - alone:+.2f})"
    )


VARIANT_ORDER = ("model", "sdp-sim", "sdp-real")


def choose_default(reports: list[dict[str, Any]]) -> tuple[str, int]:
    """(variant, seed) of the bundle the product ships: the highest validation profit on the
    real days Jun 21–30 among every variant's seeds; a tie goes to the earlier variant of
    `VARIANT_ORDER` (the hint-free one learned the decision itself), then the lower seed.
    Test scores are never read here."""
    candidates = [
        (row["validation_usd"], -VARIANT_ORDER.index(report["variant"]), -row["seed"])
        for report in reports
        for row in report["rows"]
    ]
    _, order, seed = max(candidates)
    return VARIANT_ORDER[-order], -seed


def promote(target: Path, among: list[str]) -> str:
    """Copy the bundle `choose_default` picks among these variants to `target` under the name
    `target.name` (the manifest's name is not hashed; `policy_sha256` and the deviation
    model's hash are unchanged)."""
    reports = [json.loads(p.read_text()) for p in sorted(OUT.glob("*.json"))]
    reports = [r for r in reports if r["variant"] in among and "label" not in r]
    variant, seed = choose_default(reports)
    source = OUT / f"{variant}-seed{seed}"
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source, target)
    manifest = read_manifest(target).model_copy(update={"name": target.name})
    (target / MANIFEST_FILE).write_text(manifest.dump())
    return f"{source.name} -> {target}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--variant", choices=sorted(VARIANTS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=300_000)
    parser.add_argument("--eval-every", type=int, default=10_000)
    parser.add_argument("--days", type=int, default=40, help="simulated days per seed")
    parser.add_argument(
        "--settings", help="DQN settings to change, as JSON (e.g. '{\"double_dqn\": true}')"
    )
    parser.add_argument(
        "--label", help="run an attempt under this name: a table row, never a default candidate"
    )
    parser.add_argument("--table", action="store_true", help="merge the variants' results")
    parser.add_argument(
        "--compare", type=Path, metavar="BUNDLE", help="the bundle's July actions against sdp_mpc's"
    )
    parser.add_argument(
        "--among",
        nargs="+",
        choices=VARIANT_ORDER,
        default=list(VARIANT_ORDER),
        help="--promote chooses among these variants (default: all)",
    )
    parser.add_argument(
        "--promote", type=Path, metavar="DIR", help="copy the bundle `choose_default` picks to DIR"
    )
    args = parser.parse_args(argv)
    if args.variant:
        train_variant(args.variant, args)
    if args.table:
        print(write_table())
    if args.promote:
        print(promote(args.promote, args.among))
    if args.compare:
        print(compare_with_planner(args.compare))
    if not (args.variant or args.table or args.promote or args.compare):
        parser.error("give --variant, --table, --promote or --compare")
    return 0


if __name__ == "__main__":
    sys.exit(main())
