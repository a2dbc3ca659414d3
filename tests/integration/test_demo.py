"""`rtp-battery demo`: one command, embedded broker, falls back to synthetic prices."""

import json
import subprocess
import sys
from datetime import datetime, timedelta
from pathlib import Path
from zoneinfo import ZoneInfo

from simulator.world.embedded_broker import free_port


def test_demo_runs_the_whole_loop_and_falls_back_when_comed_is_unreachable(tmp_path: Path) -> None:
    dead = f"http://127.0.0.1:{free_port()}/api"  # nothing listens: ComEd "unreachable"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "controller.cli",
            "demo",
            "--days",
            "2",
            "--no-progress",
            "--comed-base-url",
            dead,
            "--summary",
            str(tmp_path / "summary.json"),
            "--plot",
            str(tmp_path / "replay.png"),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    assert "ComEd is unreachable" in result.stdout and "synthetic" in result.stdout
    # it names the days the demo asked for, not the range of the one chunk request that failed
    today = datetime.now(ZoneInfo("America/Chicago")).date()
    asked = f"for {today - timedelta(days=2 + 3)} to {today - timedelta(days=1)}"
    assert asked in result.stdout and "(range " not in result.stdout, result.stdout
    assert "live == offline to the cent: yes" in result.stdout
    # the end of the replayed series is a known condition, not a day-ahead outage
    assert "no day-ahead prices" not in result.stderr, result.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["hours"], summary["missed_hours"]) == (48, 0)
    assert set(summary) >= {"profit_usd", "optimum_usd", "pct_of_optimum", "ledger"}
    assert (tmp_path / "replay.png").read_bytes()[:4] == b"\x89PNG"


def test_demo_downloads_recent_comed_prices_when_reachable(tmp_path: Path) -> None:
    import time

    from simulator.world.comed_api import ComedApiServer
    from simulator.world.replay_api import prints_for_hours
    from simulator.world.synthetic import synthetic_day_ahead, synthetic_series

    start = int(time.time()) - 40 * 86_400
    recent = synthetic_series(start, 40 * 24 + 1, seed=9)
    day_ahead = synthetic_day_ahead(start, 42 * 24)
    # a ComEd stand-in with real "now": 5-minute prints and the day-ahead feed
    with ComedApiServer(prints_for_hours(recent), day_ahead=day_ahead) as server:
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "controller.cli",
                "demo",
                "--days",
                "14",
                "--no-progress",
                "--comed-base-url",
                server.base_url,
                "--summary",
                str(tmp_path / "s.json"),
                "--plot",
                str(tmp_path / "p.png"),
            ],
            check=False,
            capture_output=True,
            text=True,
            timeout=300,
            cwd=tmp_path,
            env={**__import__("os").environ, "XDG_CACHE_HOME": str(tmp_path / "cache")},
        )
    assert result.returncode == 0, result.stderr
    assert "unreachable" not in result.stdout and "ComEd real-time prices" in result.stdout
    assert "live == offline to the cent: yes" in result.stdout
    # only months that have ended are cached: the current one never is
    today = datetime.now(ZoneInfo("America/Chicago")).date()
    first_month = (today - timedelta(days=14 + 3)).replace(day=1)
    cached = list((tmp_path / "cache" / "rtp-battery" / "comed").glob("comed_5min_*.json"))
    assert [p.name for p in cached] == (
        [f"comed_5min_{first_month:%Y-%m}.json"] if first_month < today.replace(day=1) else []
    )
