"""`sdp_mpc` against the nowcasts on ComEd's real prints: the stochastic DP on the deviation
model (core/sdp.py, core/deviation_model.py), fitted on June only.

Data: simulator/evaluation/print_market.py (ComEd's 5-minute prints with PJM's COMED-zone
day-ahead prices, Jun–Jul 2024). Two protocols, the model always chosen and fitted on the days
before the scored ones (its smoothing and transform by the likelihood of the next 24 prints on
the last third of its fitting days, `select_deviation_model`):

- "fit Jun 1–20": the benchmarks' split — scored on validation Jun 21–30 and both test halves;
- "fit Jun 1–30": scored on Jul 1–15, Jul 16–31 and all of July.

Rows: % of hourly perfect foresight on the slot battery ($), paper battery, default timing
(one print of latency). The rolling row refits the model before every scored day on all days
before it (its smoothing and transform as chosen on the first fit): the cheap refit a monthly
retrain can afford every day. Also the cost of one solve and of one slot's decision on this machine.

    python benchmarks/sdp.py

Prints the tables and writes benchmarks/results/sdp.md.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY
from controller.core.deviation_model import (
    DeviationModel,
    fit_deviation_model,
    select_deviation_model,
)
from controller.core.intra_hour import (
    IntraHourMarket,
    SlotDecideFn,
    SlotView,
    slot_perfect_foresight,
    slot_rollout,
)
from controller.core.nowcast import hourly_day_ahead_mpc, nowcast_mpc
from controller.core.sdp import SdpPlanner, sdp_mpc
from controller.core.slot_observation import DA5_FIT_OBSERVATION
from simulator.evaluation.print_market import load_market, periods
from simulator.shared_data import REPO_ROOT

RESULTS = REPO_ROOT / "benchmarks" / "results"
SPEC = PAPER_BATTERY


def _policies(
    market: IntraHourMarket, model: DeviationModel, first_fit_hour: int
) -> dict[str, Callable[[], SlotDecideFn]]:
    fit = DA5_FIT_OBSERVATION
    return {
        "day_ahead_mpc (hourly)": lambda: hourly_day_ahead_mpc(SPEC, market),
        "nowcast_mpc last_day_ahead L1": lambda: nowcast_mpc(SPEC, "last_day_ahead"),
        "nowcast_fit L1 (the default's rule)": lambda: nowcast_mpc(
            SPEC, fit.hint_estimate, fit.hint_carry
        ),
        f"sdp_mpc (λ {model.smoothing}, {model.transform})": lambda: sdp_mpc(SPEC, model),
        "sdp_mpc, refitted every day on all days before it": lambda: rolling_sdp_mpc(
            market, model, first_fit_hour
        ),
    }


def rolling_sdp_mpc(
    market: IntraHourMarket, model: DeviationModel, first_fit_hour: int
) -> SlotDecideFn:
    """`sdp_mpc` refitted before every Chicago day on all days before it (from
    `first_fit_hour`), with the smoothing and transform chosen once on the first fit."""
    planners: dict[int, SdpPlanner] = {}

    def decide(view: SlotView, charge_kwh: float) -> Action:
        day = view.hour // 24  # the market starts on a Chicago midnight; Jun–Jul days are 24 h
        day_start_hour = day * 24
        if day not in planners:
            planners.clear()
            refit = fit_deviation_model(
                market, first_fit_hour, day_start_hour, model.smoothing, model.transform
            )
            planners[day] = SdpPlanner(SPEC, refit, view.latency_prints)
        return Action(int(np.argmax(planners[day].q_values(view, charge_kwh))))

    return decide


def _table(
    market: IntraHourMarket,
    fit_hours: tuple[int, int],
    scored: dict[str, tuple[int, int]],
    title: str,
) -> list[str]:
    model, _ = select_deviation_model(market, *fit_hours)
    bound = {
        name: slot_perfect_foresight(market, SPEC, *hours).value_usd
        for name, hours in scored.items()
    }
    lines = [
        f"### {title}",
        "",
        "| policy | " + " | ".join(scored) + " |",
        "|---|" + "---|" * len(scored),
    ]
    lines.append(
        "| hourly perfect foresight $ | " + " | ".join(f"{bound[n]:.2f}" for n in scored) + " |"
    )
    for name, make in _policies(market, model, fit_hours[0]).items():
        cells = []
        for period, hours in scored.items():
            usd = slot_rollout(market, SPEC, make(), *hours).profit_usd
            cells.append(f"{100 * usd / bound[period]:.1f} (${usd:.2f})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    return [*lines, ""]


def _costs(market: IntraHourMarket, model: DeviationModel, hours: tuple[int, int]) -> str:
    planner = SdpPlanner(SPEC, model, 1)
    first = hours[0]
    window = market.day_ahead_at(first, 32)
    assert window is not None
    run = window[np.isfinite(window)]
    started = time.perf_counter()
    planner.solve(market.hour_start_utc(first), run)
    solve_s = time.perf_counter() - started
    planner.q_values(SlotView(market, first, 0, 1), 0.0)  # its own solve, cached
    took = []
    for slot in range(1, 12 * 12):
        view = SlotView(market, first + slot // 12, slot % 12, 1)
        started = time.perf_counter()
        planner.q_values(view, 5.0)
        took.append(time.perf_counter() - started)
    return (
        f"one solve over a {run.size}-hour day-ahead run: {solve_s:.2f} s; one slot's decision "
        f"(solve cached): median {1000 * float(np.median(took)):.1f} ms, p95 "
        f"{1000 * float(np.percentile(took, 95)):.1f} ms ({planner.solves} solve(s) for 143 "
        "decisions)"
    )


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    market = load_market()
    split = periods(market)
    june_20 = split["train Jun 1–20"]
    june = (june_20[0], split["validation Jun 21–30"][1])
    july = (split["test Jul 1–15"][0], split["test Jul 16–31"][1])
    scored_a = {k: split[k] for k in ("validation Jun 21–30", "test Jul 1–15", "test Jul 16–31")}
    scored_b = {
        "Jul 1–15": split["test Jul 1–15"],
        "Jul 16–31": split["test Jul 16–31"],
        "July": july,
    }
    lines = [
        "sdp_mpc on ComEd prints Jun–Jul 2024, paper battery; % of hourly perfect foresight ($)",
        "",
    ]
    lines += _table(market, june_20, scored_a, "fit Jun 1–20")
    lines += _table(market, june, scored_b, "fit Jun 1–30")
    model, _ = select_deviation_model(market, *june)
    lines.append(_costs(market, model, split["test Jul 1–15"]))
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sdp.md").write_text(text)


if __name__ == "__main__":
    main()
