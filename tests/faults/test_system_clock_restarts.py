"""Restart rows on the system-clock path (issue: no lost hour at start-up).

Real time, a ComEd stand-in whose "now" is the real now, a real mosquitto holding the battery's
retained state and the real wall-clock simulated battery: a start, a SIGKILL + restart, and a
broker that is down at start-up each decide the current hour by policy, once, and the battery
applies it. On the old daemon the start-up tick ran before MQTT connected and recorded
`stale_battery_state` for the hour.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from controller.core.timestamps import format_iso_utc
from simulator.faults.system_clock import ROWS, run_system_clock_row
from simulator.shared_data import REPO_ROOT

pytestmark = [
    pytest.mark.faults,
    pytest.mark.skipif(
        shutil.which("mosquitto") is None,
        reason="mosquitto not installed: apt-get install mosquitto (.ci/run does)",
    ),
]


@pytest.mark.parametrize("row", ROWS)
def test_system_clock_restart_decides_the_hour_by_policy(row: str, tmp_path: Path) -> None:
    result = run_system_clock_row(row, tmp_path, REPO_ROOT / "models" / "da-hourly")
    log = (tmp_path / "controller.log").read_text(errors="replace")[-3000:]
    assert result.reason() == "policy", log
    assert result.duplicates() == 0 and result.lost() == 0, log
    assert result.controller_exit == 0, log
    assert result.controller_starts == (2 if row == "controller_kill" else 1)


@pytest.mark.parametrize("row", ["start", "controller_kill"])
def test_system_clock_5_minute_cadence_decides_the_slot_by_policy(row: str, tmp_path: Path) -> None:
    """The `5min` daemon on the system clock: its start-up tick and the every-minute cron
    decide the current slot by policy, once, and the wall-clock battery applies it — with the
    bundled default model, whose cadence the daemon follows."""
    result = run_system_clock_row(row, tmp_path / "row", REPO_ROOT / "models" / "default")
    log = (tmp_path / "row" / "controller.log").read_text(errors="replace")[-3000:]
    assert result.hour_start_utc % 300 == 0
    (decision,) = result.hour_decisions()
    assert decision["valid_until_utc"] == format_iso_utc(result.hour_start_utc + 300), log
    assert result.reason() == "policy", log
    assert result.duplicates() == 0 and result.lost() == 0, log
    assert result.controller_exit == 0, log
