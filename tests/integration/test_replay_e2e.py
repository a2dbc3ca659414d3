"""End-to-end proof that live == offline.

30 days of real ComEd prices replayed through the real controller process (clock = "mqtt")
and the real replay process, over a real mosquitto and real HTTP, with the bundled SB3 model,
make exactly the hour-by-hour actions and the profit (to the cent) of `rtp-battery evaluate`
on the same hours.
"""

from __future__ import annotations

import csv
import json
import signal
from pathlib import Path

import pytest

from controller.core.profiles import PROFILES
from controller.price_files import load_price_file, save_price_file
from controller.shared_data import REPO_ROOT
from simulator import evaluate as ev
from tests.conftest import Broker, free_port, run_cli

DEFAULT_MODEL = REPO_ROOT / "models" / "default"
DAYS = 30


def _controller_config(tmp_path: Path, broker: Broker, api_port: int, model: Path) -> Path:
    path = tmp_path / "controller.toml"
    path.write_text(
        f'site_id = "e2e"\nstate_dir = "{tmp_path / "controller"}"\nclock = "mqtt"\n'
        f'[mqtt]\nhost = "{broker.host}"\nport = {broker.port}\n'
        f'[comed]\nbase_url = "http://127.0.0.1:{api_port}/api"\nbackoff_s = 0\n'
        f'[policy]\nmodel_dir = "{model}"\n[metrics]\nenabled = false\n'
    )
    return path


def test_replayed_month_matches_offline_evaluation_hour_by_hour(
    tmp_path: Path, mosquitto: Broker, comed_rt_2024_csv: Path
) -> None:
    if not (DEFAULT_MODEL / "manifest.json").is_file():
        pytest.fail(f"the bundled model {DEFAULT_MODEL} is missing")
    series = load_price_file(comed_rt_2024_csv)
    month = series.slice_utc(series.start_utc, series.hour_start_utc(48 + DAYS * 24))
    prices = tmp_path / "month.csv"
    save_price_file(prices, month)
    api_port = free_port()
    config = _controller_config(tmp_path, mosquitto, api_port, DEFAULT_MODEL)
    controller = run_cli("controller", "run", "--config", str(config))
    try:
        replay = run_cli(
            "simulator",
            "replay",
            "--prices",
            str(prices),
            "--config",
            str(config),
            "--summary",
            str(tmp_path / "summary.json"),
            "--http-port",
            str(api_port),
            "--no-progress",
            "--hour-timeout-s",
            "20",
        )
        out, err = replay.communicate(timeout=600)
        assert replay.returncode == 0, err
    finally:
        controller.send_signal(signal.SIGTERM)
        _, controller_err = controller.communicate(timeout=60)
    assert controller.returncode == 0, controller_err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary == {**json.loads(out), "wall_s": summary["wall_s"]}
    assert (summary["hours"], summary["missed_hours"]) == (DAYS * 24, 0)
    with open(summary["ledger"], newline="") as handle:
        ledger = list(csv.DictReader(handle))
    assert {row["reason"] for row in ledger} == {"policy"}

    profile = PROFILES["paper"]
    report = ev.evaluate([prices], ev.load_models([DEFAULT_MODEL], profile), profile)
    offline = report.rollouts[(report.series[0].name, "default")]
    assert [row["action"] for row in ledger] == [
        ("idle", "charge", "discharge")[a] for a in offline.actions
    ]
    assert [float(row["charge_before_kwh"]) for row in ledger] == list(offline.charge_before_kwh)
    assert round(summary["profit_usd"], 2) == round(offline.profit_usd, 2)
    assert summary["optimum_usd"] == pytest.approx(report.series[0].optimum_usd, abs=1e-9)
