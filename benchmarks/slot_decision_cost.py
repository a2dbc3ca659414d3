"""What one 5-minute decision of a bundle costs on this machine: the daemon's path, timed.

The daemon decides a slot with `decide_slot` (core/slot_decision.py): the bundle's observation
row through `SlotObservationBuilder.build_levels` (for `da5-sdp`, the stochastic DP's values —
one solve when the day-ahead run moves, then a look-up per slot) and the Q-network's forward
pass. This replays days of ComEd's real prints of July 2024 slot by slot through exactly that
(one builder for the run, as the daemon keeps one) and reports the solves (count, seconds)
and the decisions without a solve (median and p95 milliseconds).

    OPENBLAS_NUM_THREADS=1 python benchmarks/slot_decision_cost.py \
        [--bundle models/default benchmarks/results/model_agents/sdp-sim-seed1] [--days 3]

Writes benchmarks/results/slot_decision_cost.md.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from controller.core.cadence import PRINT_S
from controller.core.guardrails import GuardrailLimits
from controller.core.intra_hour import SlotView
from controller.core.profiles import get_profile
from controller.core.slot_decision import decide_slot
from controller.core.slot_observation import SlotObservationBuilder
from controller.core.slots import DEFAULT_TIMING
from controller.model.bundle import read_manifest
from controller.model.loader import Sb3DqnPolicy
from simulator.evaluation.print_market import load_market, periods
from simulator.shared_data import REPO_ROOT

RESULTS = REPO_ROOT / "benchmarks" / "results"


def time_decisions(bundle: Path, days: int) -> tuple[list[float], list[float], list[float], int]:
    """(seconds of the decisions that solved, wall and CPU ms of the others, slots) over
    `days` July days (CPU time: what a busy machine's scheduler does not add)."""
    torch.set_num_threads(1)
    profile = get_profile(read_manifest(bundle).profile)
    policy = Sb3DqnPolicy.load(bundle, profile)
    assert profile.slot_observation is not None
    builder = SlotObservationBuilder(
        profile.slot_observation, profile.battery, profile.cadence, policy.deviation_model
    )
    market = load_market()
    first = periods(market)["test Jul 1–15"][0]
    solving: list[float] = []
    plain: list[float] = []
    cpu: list[float] = []
    for hour in range(first, first + 24 * days):
        for slot in range(12):
            view = SlotView(market, hour, slot, DEFAULT_TIMING.latency_prints)
            slot_utc = market.hour_start_utc(hour) + slot * PRINT_S
            before = builder.hint_solves
            started, cpu_started = time.perf_counter(), time.process_time()
            decision = decide_slot(
                site_id="bench",
                view=view,
                now_utc=slot_utc + DEFAULT_TIMING.decision_delay_s,
                newest_print_utc=float(slot_utc),
                charge_kwh=6.0,
                battery_as_of_utc=float(slot_utc),
                builder=builder,
                policy=policy.decide,
                model_id=policy.model_id,
                limits=GuardrailLimits(),
                timing=DEFAULT_TIMING,
            )
            elapsed = time.perf_counter() - started
            cpu_ms = 1000 * (time.process_time() - cpu_started)
            assert decision.reason == "policy", decision.detail
            solved = builder.hint_solves > before
            (solving if solved else plain).append(elapsed if solved else 1000 * elapsed)
            if not solved:
                cpu.append(cpu_ms)
    return solving, plain, cpu, 24 * 12 * days


def _lines(bundle: Path, days: int) -> str:
    solving, plain, cpu, slots = time_decisions(bundle, days)
    manifest = read_manifest(bundle)
    p95 = float(np.percentile(plain, 95))
    solves = (
        f"{len(solving)} solve(s) as the day-ahead run moved, {statistics.mean(solving):.2f} s "
        "each (mean, the decision that solved included)"
        if solving
        else "no solve (its observation plans no stochastic DP)"
    )
    return (
        f"`{bundle.name}` (profile {manifest.profile}), {days} days of July 2024 ({slots} "
        f"slots): {solves}; the other {len(plain)} decisions median "
        f"{statistics.median(plain):.2f} ms, p95 {p95:.2f} ms, max {max(plain):.2f} ms (CPU "
        f"time: median {statistics.median(cpu):.2f} ms, p95 {np.percentile(cpu, 95):.2f} ms)."
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--bundle", type=Path, nargs="+", default=[REPO_ROOT / "models" / "default"]
    )
    parser.add_argument("--days", type=int, default=3)
    args = parser.parse_args()
    lines = [
        "One 5-minute decision through the daemon's decide_slot (observation row, hint, "
        "forward pass), this machine, one BLAS thread:",
        "",
    ] + [f"- {_lines(bundle, args.days)}" for bundle in args.bundle]
    text = "\n".join(lines) + "\n"
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "slot_decision_cost.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
