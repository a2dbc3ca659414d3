"""Full-year replay through the real loop: mosquitto + controller process + replay process.

Prints the wall time of the replay (hours stepped in lockstep over MQTT and HTTP), the
controller's peak memory (VmHWM), and checks the replay against the offline evaluation of the
same model (hour-by-hour actions and profit to the cent). Writes
`benchmarks/results/replay_speed.md`.

    python benchmarks/replay_speed.py [--prices FILE] [--model DIR]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.bundle import read_manifest
from controller.core.profiles import get_profile
from simulator.evaluation import evaluate as ev
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.shared_data import REPO_ROOT, shared_data_dir
from simulator.world.embedded_broker import free_port

RESULTS = REPO_ROOT / "benchmarks" / "results"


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


def replay_live(prices: Path, day_ahead: Path | None, model: Path) -> LiveRun:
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--prices", type=Path, default=shared_data_dir() / "comed" / "pjm_rto_rt_hourly_2016.csv"
    )
    parser.add_argument(
        "--day-ahead",
        type=Path,
        default=shared_data_dir() / "comed" / "pjm_rto_dayahead_hourly_2016.csv",
        help="day-ahead prices for a day-ahead model (the default model is one)",
    )
    parser.add_argument("--model", type=Path, default=REPO_ROOT / "models" / "default")
    args = parser.parse_args()
    profile = get_profile(read_manifest(args.model).profile)
    day_ahead = [args.day_ahead] if profile.observation.needs_day_ahead else None
    live = replay_live(args.prices, args.day_ahead if day_ahead else None, args.model)
    summary = live.summary
    report = ev.evaluate([args.prices], ev.load_models([args.model], profile), profile, day_ahead)
    offline = report.rollouts[(report.series[0].name, report.series[0].entries[-1].name)]
    same_actions = live.actions == [("idle", "charge", "discharge")[a] for a in offline.actions]
    same_profit = round(summary["profit_usd"], 2) == round(offline.profit_usd, 2)
    rows = [
        ("series", args.prices.name),
        ("hours replayed", f"{summary['hours']:,} ({summary['missed_hours']} missed)"),
        (
            "replay wall time (lockstep hours only)",
            f"{summary['wall_s']:.1f} s "
            f"({1000 * summary['wall_s'] / summary['hours']:.2f} ms/hour)",
        ),
        ("total wall time (incl. start-up)", f"{live.total_s:.1f} s"),
        ("controller peak memory (VmHWM)", f"{live.peak_mib:.0f} MiB"),
        ("profit live / offline", f"${summary['profit_usd']:.2f} / ${offline.profit_usd:.2f}"),
        ("same hour-by-hour actions as evaluate", "yes" if same_actions else "NO"),
        ("same profit to the cent", "yes" if same_profit else "NO"),
    ]
    table = "| measure | value |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)
    print(table)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "replay_speed.md").write_text(
        f"`python benchmarks/replay_speed.py` on this machine (2 cores):\n\n{table}\n"
    )


if __name__ == "__main__":
    main()
