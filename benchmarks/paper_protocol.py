"""Paper protocol benchmark: one DQN agent per full-year series, cross-tested.

Trains each agent with `rtp-battery train` defaults (200,000 steps, lr 1e-4, greedy evaluation
every 10,000 steps, best kept), then evaluates every agent and every baseline on every series
next to the perfect-foresight optimum. Prints the table and writes
`benchmarks/results/paper_protocol.{md,json}` plus the figures. Measure; do not tune to it.

    python benchmarks/paper_protocol.py [--steps 200000] [--jobs 2] [--seed 0]
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from controller.core.profiles import get_profile
from controller.model.bundle import read_manifest
from simulator.evaluation import evaluate as ev
from simulator.evaluation import plots
from simulator.shared_data import REPO_ROOT, full_year_series_paths, shared_data_dir
from simulator.training.train import TrainConfig, train

RESULTS = REPO_ROOT / "benchmarks" / "results"


def _train_one(
    prices: Path, out: Path, steps: int, seed: int, reuse: bool, profile: str
) -> tuple[str, float]:
    if reuse and (out / "manifest.json").is_file():
        manifest = read_manifest(out)
        if manifest.steps == steps and manifest.seed == seed and manifest.profile == profile:
            return out.name, float(manifest.evaluation["train_wall_s"])
    manifest = train(
        TrainConfig(prices=prices, out=out, steps=steps, seed=seed, progress=False, profile=profile)
    )
    return out.name, float(manifest.evaluation["train_wall_s"])


def summary_markdown(report: ev.Evaluation) -> str:
    """One row per series: optimum, baselines and agents in % of perfect."""
    lines = [
        "| series | optimum $ | persistence MPC | median-7d MPC | threshold | own agent "
        "| other agents (mean, out of sample) | others' normalised score |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in report.series:
        by_name = {e.name: e for e in s.entries}
        own = next((e for e in s.entries if e.trained_on_this_series), None)
        others = [e for e in s.entries if e.kind == "model" and not e.trained_on_this_series]
        mean_pct = sum(e.pct_of_optimum for e in others) / len(others) if others else float("nan")
        scores = [e.normalised_score for e in others if e.normalised_score is not None]
        mean_score = 100 * sum(scores) / len(scores) if scores else float("nan")
        cells = [
            s.name,
            f"{s.optimum_usd:.2f}",
            *(
                f"{by_name[b].pct_of_optimum:.1f} %"
                for b in ("persistence_mpc", "median7_mpc", "threshold")
            ),
            f"{own.pct_of_optimum:.1f} % (${own.profit_usd:.2f})" if own else "",
            f"{mean_pct:.1f} %",
            f"{mean_score:.1f} %",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _train_all(
    series: list[Path], bundles: dict[str, Path], args: argparse.Namespace
) -> dict[str, float]:
    """One agent per series, `args.jobs` at a time; wall seconds by series name."""
    wall_s: dict[str, float] = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = [
            pool.submit(
                _train_one, p, bundles[p.stem], args.steps, args.seed, args.reuse, args.profile
            )
            for p in series
        ]
        for future in tqdm(as_completed(futures), total=len(futures), desc="agents", unit="agent"):
            name, seconds = future.result()
            wall_s[name] = seconds
    return wall_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="agents trained in parallel")
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="keep bundles already trained with the same steps and seed",
    )
    parser.add_argument(
        "--profile",
        default="paper",
        help="MDP profile (paper = the paper's; tod adds the hour of day)",
    )
    parser.add_argument("--models-dir", type=Path, help="default: results/paper_protocol_models")
    args = parser.parse_args()
    suffix = "" if args.profile == "paper" else f"_{args.profile}"
    models_dir = args.models_dir or RESULTS / f"paper_protocol_models{suffix}"
    series = full_year_series_paths()
    if not series:
        raise SystemExit(
            f"no full-year series under {shared_data_dir() / 'comed'}; set "
            "RTP_BATTERY_DATA_DIR to the directory holding comed/*.csv"
        )
    bundles = {p.stem: models_dir / p.stem for p in series}
    wall_s = _train_all(series, bundles, args)
    profile = get_profile(args.profile)
    report = ev.evaluate(series, ev.load_models(list(bundles.values()), profile), profile)
    table = ev.format_table(report)
    timing = "\n".join(
        f"wall time to train {name}: {wall_s[name]:.0f} s ({args.steps} steps, jobs={args.jobs})"
        for name in sorted(wall_s)
    )
    summary = summary_markdown(report)
    print(table)
    print()
    print(summary)
    print(timing)
    RESULTS.mkdir(parents=True, exist_ok=True)
    markdown = (
        summary
        + "\n"
        + ev.format_markdown(report)
        + "\n"
        + "\n".join(f"- {line}" for line in timing.splitlines())
        + "\n"
    )
    (RESULTS / f"paper_protocol{suffix}.md").write_text(markdown, encoding="utf-8")
    payload = report.to_json() | {"train_wall_s": wall_s, "steps": args.steps, "seed": args.seed}
    (RESULTS / f"paper_protocol{suffix}.json").write_text(
        json.dumps(payload, indent=2) + "\n", encoding="utf-8"
    )
    for path in plots.write_all(
        report, list(bundles.values()), RESULTS / f"paper_protocol_plots{suffix}"
    ):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
