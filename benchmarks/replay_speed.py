"""Replay speed through the real loop: mosquitto + controller process + replay process.

Two rows, as a user runs them:
- the full hourly year (`pjm_rto_rt_hourly_2016.csv`, 8,736 lockstep hours) with the bundled
  hourly agent (`models/da-hourly`);
- a 30-day 5-minute month (ComEd's real prints from June 2024, imported from the shared raw
  export by `prices import`'s code; 8,640 lockstep slots) with the bundled 5-minute agent
  (`models/default`, `da5-fit`), the controller at the bundle's `5min` cadence. The month
  overlaps the model's training days: the row measures the loop, not the policy.

For each: the replay's wall time (lockstep steps only, over MQTT and HTTP), the total with
start-up, the controller's peak memory (VmHWM), and the check against the offline evaluation of
the same model (step-by-step actions and profit to the cent). Writes
`benchmarks/results/replay_speed.md`.

    python benchmarks/replay_speed.py [--only hourly|5min] [--repeat 3] [--model DIR]
                                      [--slot-model DIR]

Each row is replayed `--repeat` times (default 3): the wall times are their median and range,
because on this 2-core VM the same code's lockstep replay varies by ±15 % from run to run (the
vCPUs' idle wake-ups are most of a step's latency: with a niced busy loop on one core the
5-minute month ran 55.7 s against 61–64 s without it). Every run is checked against the offline
evaluation.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.adapters.comed.archive import import_raw_export
from controller.core.profiles import get_profile
from controller.model.bundle import read_manifest
from controller.price_files import load_price_file, load_print_file, save_print_file
from simulator.evaluation import evaluate as ev
from simulator.evaluation.evaluate_slots import evaluate_slots
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.shared_data import REPO_ROOT, shared_data_dir
from simulator.world.embedded_broker import free_port

RESULTS = REPO_ROOT / "benchmarks" / "results"
COMED = shared_data_dir() / "comed"
HISTORY_HOURS = 48
MONTH_DAYS = 30
ACTIONS = ("idle", "charge", "discharge")


def _peak_rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@dataclass
class LiveRun:
    """What the lockstep replay recorded, and what it cost."""

    summary: dict[str, Any]
    actions: list[str]
    total_s: float
    peak_mib: float


def replay_live(prices: Path, day_ahead: Path | None, model: Path, cadence: str) -> LiveRun:
    """The real controller and replay processes over mosquitto, as a user runs them."""
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch)
        broker = MosquittoBroker.start_in(tmp / "broker")
        api_port = free_port()
        config = tmp / "controller.toml"
        config.write_text(
            f'site_id = "bench"\nstate_dir = "{tmp / "state"}"\nclock = "mqtt"\n'
            f'log_level = "WARNING"\n[mqtt]\nhost = "127.0.0.1"\nport = {broker.port}\n'
            f'[comed]\nbase_url = "http://127.0.0.1:{api_port}/api"\n'
            f'[schedule]\ncadence = "{cadence}"\n'
            f'[policy]\nmodel_dir = "{model}"\n[metrics]\nenabled = false\n'
        )
        cli = [sys.executable, "-m", "controller.cli"]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        started = time.monotonic()
        controller = subprocess.Popen([*cli, "controller", "run", "--config", str(config)], env=env)
        summary_path = tmp / "summary.json"
        replay = [*cli, "simulator", "replay", "--prices", str(prices), "--config", str(config)]
        replay += ["--day-ahead", str(day_ahead)] if day_ahead else []
        replay += ["--summary", str(summary_path), "--http-port", str(api_port)]
        try:
            subprocess.run(replay, env=env, check=True, stdout=subprocess.DEVNULL)
            total_s = time.monotonic() - started
            peak_mib = _peak_rss_mib(controller.pid)
        finally:
            controller.send_signal(signal.SIGTERM)
            controller.wait(60)
            broker.stop()
        summary = json.loads(summary_path.read_text())
        with open(summary["ledger"], newline="") as handle:
            actions = [row["action"] for row in csv.DictReader(handle)]
    return LiveRun(summary, actions, total_s, peak_mib)


@dataclass
class Row:
    """One benchmark row: what was replayed and how it went."""

    label: str
    series: str
    steps: str
    unit: str
    runs: list[LiveRun]
    offline_usd: float
    offline_actions: list[str]

    def cells(self) -> list[str]:
        """The row's values, in the order of `MEASURES`: times as the median of the runs with
        their range (this 2-core VM's run-to-run spread is wide), checks over every run."""
        summary = self.runs[0].summary
        steps = summary.get("slots", summary["hours"])
        walls = [run.summary["wall_s"] for run in self.runs]
        wall = statistics.median(walls)
        spread = ""
        if len(walls) > 1:
            spread = f", {min(walls):.1f}–{max(walls):.1f} s over {len(walls)} runs"
        same_profit = all(
            round(run.summary["profit_usd"], 2) == round(self.offline_usd, 2) for run in self.runs
        )
        same_actions = all(run.actions == self.offline_actions for run in self.runs)
        return [
            self.series,
            self.steps,
            f"{wall:.1f} s ({1000 * wall / steps:.2f} ms/{self.unit}{spread})",
            f"{statistics.median(run.total_s for run in self.runs):.1f} s",
            f"{max(run.peak_mib for run in self.runs):.0f} MiB",
            f"${summary['profit_usd']:.2f} / ${self.offline_usd:.2f}",
            "yes" if same_actions else "NO",
            "yes" if same_profit else "NO",
        ]


MEASURES = (
    "series",
    "steps replayed",
    "replay wall time (lockstep steps only)",
    "total wall time (incl. start-up)",
    "controller peak memory (VmHWM)",
    "profit live / offline",
    "same step-by-step actions as evaluate",
    "same profit to the cent",
)


def hourly_row(prices: Path, day_ahead: Path, model: Path, repeat: int) -> Row:
    """The full hourly year, `repeat` times."""
    profile = get_profile(read_manifest(model).profile)
    days = [day_ahead] if profile.observation.needs_day_ahead else None
    runs = [replay_live(prices, day_ahead if days else None, model, "hour") for _ in range(repeat)]
    report = ev.evaluate([prices], ev.load_models([model], profile), profile, days)
    offline = report.rollouts[(report.series[0].name, report.series[0].entries[-1].name)]
    summary = runs[0].summary
    return Row(
        "hourly year",
        prices.name,
        f"{summary['hours']:,} hours ({summary['missed_hours']} missed)",
        "hour",
        runs,
        offline.profit_usd,
        [ACTIONS[a] for a in offline.actions],
    )


def month_of_prints(imported: Path, day_ahead: Path, out: Path) -> Path:
    """30 days of real 5-minute prints from the day-ahead file's first day (48 h before it as
    history), from the raw export as the product's own importer wrote them."""
    start = load_price_file(day_ahead).start_utc - HISTORY_HOURS * 3600
    end = start + (HISTORY_HOURS + MONTH_DAYS * 24) * 3600
    path = out / "comed_5min_month.csv"
    save_print_file(path, load_print_file(imported).hours_between(start, end))
    return path


def slot_row(raw_export: Path, day_ahead: Path, model: Path, repeat: int) -> Row:
    """The 5-minute month."""
    with tempfile.TemporaryDirectory() as scratch:
        work = Path(scratch)
        imported = import_raw_export(raw_export, work / "imported").five_minute_path
        profile = get_profile(read_manifest(model).profile)
        if not profile.cadence.decides_inside_the_hour:
            raise SystemExit(f"{model}: profile {profile.name} decides hours; give a da5 bundle")
        prints = month_of_prints(imported, day_ahead, work)
        runs = [replay_live(prints, day_ahead, model, "5min") for _ in range(repeat)]
        report = evaluate_slots([prints], ev.load_models([model], profile), profile, [day_ahead])
        series = report.series[0]
        offline = report.slot_rollouts[(series.name, read_manifest(model).name)]
    summary = runs[0].summary
    return Row(
        "5-minute month",
        f"{raw_export.name}, {series.start_utc[:10]} + {MONTH_DAYS} days",
        f"{summary['slots']:,} slots ({summary['missed_slots']} missed)",
        "slot",
        runs,
        offline.profit_usd,
        [ACTIONS[a] for a in offline.actions.ravel()],
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("hourly", "5min"), help="run one row only")
    parser.add_argument("--prices", type=Path, default=COMED / "pjm_rto_rt_hourly_2016.csv")
    parser.add_argument(
        "--day-ahead",
        type=Path,
        default=COMED / "pjm_rto_dayahead_hourly_2016.csv",
        help="day-ahead prices for the hourly row's model (the bundled hourly agent uses them)",
    )
    parser.add_argument("--model", type=Path, default=REPO_ROOT / "models" / "da-hourly")
    parser.add_argument(
        "--raw-export", type=Path, default=COMED / "raw" / "comed_5minute_2024_may_jul.txt"
    )
    parser.add_argument(
        "--slot-day-ahead", type=Path, default=COMED / "pjm_comed_dayahead_hourly_2024_jun_jul.csv"
    )
    parser.add_argument(
        "--slot-model",
        type=Path,
        default=REPO_ROOT / "models" / "default",
        help="a 5-minute bundle (default: the bundled models/default, da5-fit)",
    )
    parser.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="replays per row; times are their median and range (default 3)",
    )
    args = parser.parse_args()
    if args.repeat < 1:
        parser.error("--repeat must be at least 1")
    rows = []
    if args.only in (None, "hourly"):
        rows.append(hourly_row(args.prices, args.day_ahead, args.model, args.repeat))
    if args.only in (None, "5min"):
        rows.append(slot_row(args.raw_export, args.slot_day_ahead, args.slot_model, args.repeat))
    header = "| measure | " + " | ".join(r.label for r in rows) + " |\n"
    header += "|---|" + "---|" * len(rows) + "\n"
    cells = [r.cells() for r in rows]
    table = header + "\n".join(
        f"| {m} | " + " | ".join(c[i] for c in cells) + " |" for i, m in enumerate(MEASURES)
    )
    print(table)
    if args.only is None:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "replay_speed.md").write_text(
            f"`python benchmarks/replay_speed.py --repeat {args.repeat}` on this machine "
            f"(2 cores):\n\n{table}\n"
        )


if __name__ == "__main__":
    main()
