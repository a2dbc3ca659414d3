"""What a longer step costs: the same rules at 5, 10, 15, 30 and 60 minutes on ComEd's prints.

A Powerwall owner whose vendor API is rate-limited may only command the battery every 15 or 30
minutes (the `da15-fit` profile, core/cadence.py). This table says what that costs, on the
splits of benchmarks/intra_hour.py (simulator/evaluation/print_market.py: ComEd's real 5-minute
prints with PJM's COMED-zone day-ahead prices, Jun–Jul 2024; the paper battery; the default
timing model):

- perfect foresight at each cadence (the exact DP on the step battery, billed at each hour's
  mean) — the bound of any controller that commands the battery that often;
- `nowcast_fit` at each cadence: the bundled default's rule (the `da5-fit` plan hint: last
  print weighted 0.5 against the day-ahead price, the fitted carry), re-planned every step;
- the hourly `day_ahead_mpc`, held for the hour (the same at every cadence).

Every figure is % of **5-minute** hourly perfect foresight (and $), so the rows compare.

    python benchmarks/cadence.py

Prints the table and writes benchmarks/results/cadence.md, and cadence_day.png: the spikiest
test day, the fitted nowcast every 5 and every 15 minutes next to the hourly planner.
"""

from __future__ import annotations

import argparse

from controller.core.battery import PAPER_BATTERY
from controller.core.cadence import FIVE_MINUTES, Cadence
from controller.core.intra_hour import IntraHourMarket, slot_perfect_foresight, slot_rollout
from controller.core.nowcast import hourly_day_ahead_mpc, nowcast_mpc
from controller.core.slot_observation import DA5_FIT_OBSERVATION
from simulator.evaluation.intra_hour_plot import day_plot, spikiest_day
from simulator.evaluation.print_market import load_market, periods
from simulator.shared_data import REPO_ROOT

RESULTS = REPO_ROOT / "benchmarks" / "results"

CADENCES = [Cadence(s) for s in (300, 600, 900, 1800, 3600)]
SPLITS = ("validation Jun 21–30", "test Jul 1–15", "test Jul 16–31")


def main() -> None:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args()
    market = load_market()
    split = periods(market)
    spec = PAPER_BATTERY
    weight, carry = DA5_FIT_OBSERVATION.hint_estimate, DA5_FIT_OBSERVATION.hint_carry
    bound = {s: slot_perfect_foresight(market, spec, *split[s]).value_usd for s in SPLITS}
    rows: list[tuple[str, dict[str, float]]] = []
    for cadence in CADENCES:
        optimum = {
            s: slot_perfect_foresight(market, spec, *split[s], cadence=cadence).value_usd
            for s in SPLITS
        }
        rows.append((f"perfect foresight, {cadence}", optimum))
    for cadence in CADENCES:
        rule = {
            s: slot_rollout(
                market, spec, nowcast_mpc(spec, weight, carry, cadence), *split[s], cadence=cadence
            ).profit_usd
            for s in SPLITS
        }
        rows.append((f"nowcast_fit, {cadence}", rule))
    held = {
        s: slot_rollout(market, spec, hourly_day_ahead_mpc(spec, market), *split[s]).profit_usd
        for s in SPLITS
    }
    rows.append(("day_ahead_mpc (hourly, held)", held))
    lines = [
        f"Cadence, ComEd prints Jun–Jul 2024, paper battery; % of {FIVE_MINUTES} hourly perfect "
        "foresight ($)",
        "",
        "| policy | " + " | ".join(SPLITS) + " |",
        "|---|" + "---|" * len(SPLITS),
    ]
    for name, usd in rows:
        cells = [f"{100 * usd[s] / bound[s]:.1f} (${usd[s]:.2f})" for s in SPLITS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "cadence.md").write_text(text)
    _plot_day(market, split["test Jul 1–15"], weight, carry)


def _plot_day(
    market: IntraHourMarket, hours: tuple[int, int], weight: float, carry: tuple[float, ...]
) -> None:
    """The spikiest test day at 5 and 15 minutes, beside the hourly planner held for the hour."""
    spec = PAPER_BATTERY
    rollouts = {
        "day_ahead_mpc (hourly, held)": slot_rollout(
            market, spec, hourly_day_ahead_mpc(spec, market), *hours
        )
    }
    for cadence in (FIVE_MINUTES, Cadence(900)):
        rule = nowcast_mpc(spec, weight, carry, cadence)
        rollouts[f"nowcast_fit, {cadence}"] = slot_rollout(
            market, spec, rule, *hours, cadence=cadence
        )
    print(day_plot(market, rollouts, spikiest_day(market, *hours), RESULTS / "cadence_day.png"))


if __name__ == "__main__":
    main()
