"""The savings report as people read it: a monthly table (terminal and Markdown) and a PNG."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from simulator.evaluation.savings import PERFECT, SavingsReport

__all__ = ["format_markdown", "format_table", "plot", "write_report"]

_COLOURS = {PERFECT: "#1f77b4", "day-ahead planner": "#ff7f0e", "nowcast_mpc": "#2ca02c"}
_OTHER_COLOURS = ("#9467bd", "#8c564b", "#e377c2")
"""A trained bundle's row (and any other): never one of the planners' colours."""


def _header(report: SavingsReport) -> list[str]:
    rule = report.rule
    charging = "grid charging" if rule["grid_charging"] else "no grid charging"
    battery = report.battery
    return [
        f"Savings on the ComEd Hourly Pricing supply charge, {report.start_utc} … "
        f"{report.end_utc} ({report.cadence} steps)",
        f"prices {report.prices}; load {report.load} (net {report.net_load_kwh:,.0f} kWh); "
        f"battery {battery['capacity_kwh']:g} kWh / {battery['max_energy_per_hour_kwh']:g} kW, "
        f"round trip {100 * battery['round_trip_efficiency']:.0f} %; export {rule['export']}, "
        f"{charging}",
        f"bill without a battery: ${report.bill_without_usd:,.2f}",
    ]


def _rows(report: SavingsReport) -> tuple[list[str], list[list[str]]]:
    names = [p.name for p in report.policies]
    head = ["month", "bill without", *(f"saved: {n}" for n in names)]
    body = []
    for i, month in enumerate(report.months):
        cells = [month, f"${report.bill_without_by_month_usd[i]:,.2f}"]
        cells += [f"${p.months[i].savings_usd:,.2f}" for p in report.policies]
        body.append(cells)
    total = ["total", f"${report.bill_without_usd:,.2f}"]
    total += [f"${p.savings_usd:,.2f} ({p.pct_of_perfect:.1f} %)" for p in report.policies]
    body.append(total)
    return head, body


def format_table(report: SavingsReport) -> str:
    """A fixed-width table for the terminal."""
    head, body = _rows(report)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    lines = [*_header(report), ""]
    for row in [head, *body]:
        lines.append("  ".join(cell.rjust(w) for cell, w in zip(row, widths, strict=True)))
    share = [
        f"{p.name}: {100 * p.savings_usd / report.bill_without_usd:.1f} % of the bill, "
        f"{p.seconds:.1f} s"
        for p in report.policies
        if report.bill_without_usd > 0
    ]
    return "\n".join([*lines, "", *share]) + "\n"


def format_markdown(report: SavingsReport) -> str:
    """The same table in Markdown (percentages are of the perfect-foresight savings)."""
    head, body = _rows(report)
    lines = [f"{line}  " for line in _header(report)]
    lines += ["", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def plot(report: SavingsReport, path: Path) -> Path:
    """Top: the monthly bill without the battery and with each rule; bottom: what each saved."""
    months = report.months
    x = np.arange(len(months))
    width = 0.8 / (len(report.policies) + 1)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7.5), sharex=True)
    top.bar(
        x - 0.4 + width / 2,
        report.bill_without_by_month_usd,
        width,
        color="#999999",
        label="no battery",
    )
    others = iter(_OTHER_COLOURS)
    for i, policy in enumerate(report.policies, start=1):
        colour = _COLOURS.get(policy.name) or next(others, None)
        with_battery = [m.bill_with_usd for m in policy.months]
        saved = [m.savings_usd for m in policy.months]
        offset = x - 0.4 + width / 2 + i * width
        top.bar(offset, with_battery, width, color=colour, label=policy.name)
        label = f"{policy.name}: ${policy.savings_usd:,.0f} ({policy.pct_of_perfect:.0f} %)"
        bottom.bar(offset, saved, width, color=colour, label=label)
    top.set_ylabel("supply charge ($ per month)")
    top.set_title(_header(report)[0], fontsize=10)
    top.legend(fontsize=8, ncol=2, loc="upper left", framealpha=0.9)
    bottom.set_ylabel("saved by the battery ($ per month)")
    bottom.axhline(0, color="black", linewidth=0.8)
    bottom.legend(fontsize=8)
    bottom.set_xticks(x, months, rotation=45 if len(months) > 6 else 0)
    for ax in (top, bottom):
        ax.grid(axis="y", alpha=0.3)
    fig.text(0.01, 0.005, _header(report)[1], fontsize=7)
    fig.tight_layout(rect=(0, 0.02, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_report(report: SavingsReport, out_dir: Path) -> list[Path]:
    """savings.json, savings.md and savings.png in `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "savings.json"
    json_path.write_text(json.dumps(report.to_json(), indent=2) + "\n", encoding="utf-8")
    md_path = out_dir / "savings.md"
    md_path.write_text(format_markdown(report), encoding="utf-8")
    return [json_path, md_path, plot(report, out_dir / "savings.png")]
