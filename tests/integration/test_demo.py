"""`rtp-battery demo`: one command, embedded broker, falls back to synthetic prices."""

import json
import subprocess
import sys
from pathlib import Path

from simulator.embedded_broker import free_port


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
    assert "live == offline to the cent: yes" in result.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert (summary["hours"], summary["missed_hours"]) == (48, 0)
    assert set(summary) >= {"profit_usd", "optimum_usd", "pct_of_optimum", "ledger"}
    assert (tmp_path / "replay.png").read_bytes()[:4] == b"\x89PNG"
