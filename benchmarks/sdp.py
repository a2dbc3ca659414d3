"""`sdp_mpc` against the nowcasts on ComEd's real prints: the stochastic DP on the deviation
model (core/sdp.py, core/deviation_model.py), fitted on June only.

Data: simulator/evaluation/print_market.py (ComEd's 5-minute prints with PJM's COMED-zone
day-ahead prices, Jun–Jul 2024). Two protocols, the model always chosen and fitted on the days
before the scored ones (`choose_deviation_model`: within each bucket scheme its smoothing and
transform by the likelihood of the next 24 prints on the last third of its fitting days, the
scheme by the one-step likelihood there):

- "fit Jun 1–20": the benchmarks' split — scored on validation Jun 21–30 and both test halves;
- "fit Jun 1–30": scored on Jul 1–15, Jul 16–31 and all of July.

Rows: % of hourly perfect foresight on the slot battery ($), default timing (one print of
latency); the paper battery on both protocols, with `sdp_mpc` on each bucket scheme (the one
the training likelihood chose marked), and the lossy battery (90 % round trip, 1 ¢/kWh cycle
cost, 10 % reserve: 835 slot levels) on the second. The rolling row refits the model before
every scored day on all days before it (its scheme, smoothing and transform as chosen on the
first fit): the cheap refit a monthly retrain can afford every day. Also the cost of one solve
and of one slot's decision on this machine, for each battery.

    OPENBLAS_NUM_THREADS=1 python benchmarks/sdp.py

(one BLAS thread: on a busy machine a threaded matrix product waits for the other cores; the
cost lines say how many threads ran). Prints the tables and writes benchmarks/results/sdp.md.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Callable

import numpy as np

from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY, BatterySpec
from controller.core.day_ahead import WINDOW_HOURS
from controller.core.deviation_model import (
    DeviationModel,
    DeviationSelection,
    choose_deviation_model,
    fit_deviation_model,
)
from controller.core.forecasts import known_day_ahead_run
from controller.core.intra_hour import (
    IntraHourMarket,
    SlotDecideFn,
    SlotView,
    slot_perfect_foresight,
    slot_rollout,
)
from controller.core.nowcast import hourly_day_ahead_mpc, nowcast_mpc
from controller.core.profiles import LOSSY_BATTERY
from controller.core.sdp import SdpPlanner, sdp_mpc
from controller.core.slot_observation import DA5_FIT_OBSERVATION
from simulator.evaluation.print_market import load_market, periods
from simulator.shared_data import REPO_ROOT

RESULTS = REPO_ROOT / "benchmarks" / "results"
SCHEME_NAMES = {"hour_of_day": "hour-of-day buckets", "day_ahead_tercile": "day-ahead terciles"}
Policies = dict[str, Callable[[], SlotDecideFn]]


def _sdp(spec: BatterySpec, model: DeviationModel) -> Callable[[], SlotDecideFn]:
    return lambda: sdp_mpc(spec, model)


def _sdp_rows(spec: BatterySpec, selection: DeviationSelection) -> Policies:
    """`sdp_mpc` on each scheme's model, the one the training likelihood chose marked."""
    rows: Policies = {}
    for scheme, model in selection.per_scheme.items():
        chosen = " — **chosen**" if model is selection.model else ""
        name = f"sdp_mpc, {SCHEME_NAMES[scheme]} (λ {model.smoothing}, {model.transform}){chosen}"
        rows[name] = _sdp(spec, model)
    return rows


def _paper_policies(
    market: IntraHourMarket, selection: DeviationSelection, first_fit_hour: int
) -> Policies:
    spec, fit = PAPER_BATTERY, DA5_FIT_OBSERVATION
    return {
        "day_ahead_mpc (hourly)": lambda: hourly_day_ahead_mpc(spec, market),
        "nowcast_mpc last_day_ahead L1": lambda: nowcast_mpc(spec, "last_day_ahead"),
        "nowcast_fit L1 (the default's rule)": lambda: nowcast_mpc(
            spec, fit.hint_estimate, fit.hint_carry
        ),
        **_sdp_rows(spec, selection),
        "sdp_mpc (chosen), refitted every day on all days before it": lambda: rolling_sdp_mpc(
            market, selection.model, first_fit_hour
        ),
    }


def rolling_sdp_mpc(
    market: IntraHourMarket, model: DeviationModel, first_fit_hour: int
) -> SlotDecideFn:
    """`sdp_mpc` refitted before every Chicago day on all days before it (from
    `first_fit_hour`), with the scheme, smoothing and transform chosen once on the first fit."""
    planners: dict[int, SdpPlanner] = {}

    def decide(view: SlotView, charge_kwh: float) -> Action:
        day = view.hour // 24  # the market starts on a Chicago midnight; Jun–Jul days are 24 h
        day_start_hour = day * 24
        if day not in planners:
            planners.clear()
            refit = fit_deviation_model(
                market,
                first_fit_hour,
                day_start_hour,
                model.smoothing,
                model.transform,
                model.scheme,
            )
            planners[day] = SdpPlanner(PAPER_BATTERY, refit, view.latency_prints)
        return Action(int(np.argmax(planners[day].q_values(view, charge_kwh))))

    return decide


def _table(
    market: IntraHourMarket,
    spec: BatterySpec,
    policies: Policies,
    scored: dict[str, tuple[int, int]],
    title: str,
) -> list[str]:
    bound = {
        name: slot_perfect_foresight(market, spec, *hours).value_usd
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
    for name, make in policies.items():
        cells = []
        for period, hours in scored.items():
            usd = slot_rollout(market, spec, make(), *hours).profit_usd
            cells.append(f"{100 * usd / bound[period]:.1f} (${usd:.2f})")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        print(lines[-1], flush=True)
    return [*lines, ""]


def _choice(selection: DeviationSelection, fitted: str) -> str:
    """The scheme's one-step scores, the rule's evidence (training days only)."""
    scores = ", ".join(f"{SCHEME_NAMES[s]} {v:.4f}" for s, v in selection.one_step_scores.items())
    model = selection.model
    edges = ""
    if model.scheme == "day_ahead_tercile":
        edges = f"; tercile edges {model.tercile_edges_cents[0]:.2f}, "
        edges += f"{model.tercile_edges_cents[1]:.2f} ¢/kWh"
    return (
        f"Bucket scheme ({fitted}): one-step log-likelihood per print on the last third of the "
        f"fitting days, each scheme at its best λ and transform: {scores} → "
        f"{SCHEME_NAMES[model.scheme]}{edges}."
    )


def _costs(market: IntraHourMarket, spec: BatterySpec, model: DeviationModel, day: int) -> str:
    """One solve at midnight (a 24-hour run) and right after tomorrow's prices count as
    published (17:00 Chicago, the longest run), then the slot decisions after the first."""
    planner = SdpPlanner(spec, model, 1)
    timings = []
    for hour in (day, day + 17):
        window, previous = market.day_ahead_at(hour, WINDOW_HOURS), market.day_ahead_at(hour - 1, 1)
        assert window is not None and previous is not None
        run = known_day_ahead_run(window)
        started = time.perf_counter()
        planner.solve(market.hour_start_utc(hour), run, float(previous[0]))
        timings.append((run.size, time.perf_counter() - started))
    planner.q_values(SlotView(market, day, 0, 1), 0.0)  # its own solve, cached
    time.sleep(1.0)  # in the daemon a decision comes minutes after the solve
    wall, cpu = [], []
    for _ in range(3):  # 3 passes over 143 slots: a p95 of 429 decisions
        for slot in range(1, 12 * 12):
            view = SlotView(market, day + slot // 12, slot % 12, 1)
            started, started_cpu = time.perf_counter(), time.thread_time()
            planner.q_values(view, 5.0)
            wall.append(time.perf_counter() - started)
            cpu.append(time.thread_time() - started_cpu)
    solves = "; ".join(f"over a {n}-hour day-ahead run {s:.2f} s" for n, s in timings)
    return (
        f"{len(planner.planner.levels_kwh)} slot levels — one solve {solves}; one slot's decision "
        f"(solve cached): median {_ms(wall, 50)}, p95 {_ms(wall, 95)} (CPU time: median "
        f"{_ms(cpu, 50)}, p95 {_ms(cpu, 95)}; {planner.solves} solve(s) for {len(wall)} "
        f"decisions; BLAS threads: {os.environ.get('OPENBLAS_NUM_THREADS', 'default')})"
    )


def _ms(seconds: list[float], percentile: int) -> str:
    return f"{1000 * float(np.percentile(seconds, percentile)):.2f} ms"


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
    lines = ["sdp_mpc on ComEd prints Jun–Jul 2024; % of hourly perfect foresight ($)", ""]
    chosen_20 = choose_deviation_model(market, *june_20)
    chosen_30 = choose_deviation_model(market, *june)
    for selection, title, fit, scored in (
        (chosen_20, "fit Jun 1–20", june_20, scored_a),
        (chosen_30, "fit Jun 1–30", june, scored_b),
    ):
        policies = _paper_policies(market, selection, fit[0])
        lines += _table(market, PAPER_BATTERY, policies, scored, f"{title}, paper battery")
        lines += [_choice(selection, title), ""]
    lossy = {
        "nowcast_mpc last_day_ahead L1": lambda: nowcast_mpc(LOSSY_BATTERY, "last_day_ahead"),
        **_sdp_rows(LOSSY_BATTERY, chosen_30),
    }
    lines += _table(market, LOSSY_BATTERY, lossy, scored_b, "fit Jun 1–30, lossy battery")
    lines.append("Cost (fit Jun 1–30's model, Jul 1):")
    lines.append("")
    for name, spec in (("paper", PAPER_BATTERY), ("lossy", LOSSY_BATTERY)):
        lines.append(f"- {name} battery: {_costs(market, spec, chosen_30.model, july[0])}")
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "sdp.md").write_text(text)


if __name__ == "__main__":
    main()
