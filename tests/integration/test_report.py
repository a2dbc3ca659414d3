"""`rtp-battery report` on a real state dir: the ledger and price store a slot loop wrote."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from controller.core.cadence import FIVE_MINUTES
from controller.core.hindsight import hindsight_cents
from controller.core.profiles import get_profile
from simulator.shared_data import REPO_ROOT
from tests.conftest import run_cli
from tests.intra_hour_market import spiky_market
from tests.slot_stack import run_da5_fit_model, slot_rewards


def test_report_prints_each_day_next_to_perfect_foresight_and_draws_it(tmp_path: Path) -> None:
    market = spiky_market(hours=80, seed=7)
    run_da5_fit_model(tmp_path, market, 48, 25 * 12 + 3)  # Jun 3 whole, Jun 4 begun
    config = tmp_path / "controller.toml"
    config.write_text(
        f'state_dir = "{tmp_path}"\n[policy]\nmodel_dir = "{REPO_ROOT / "models" / "da5-fit"}"\n'
    )
    plot = tmp_path / "report.png"
    proc = run_cli(
        "report",
        "--config",
        str(config),
        "--since",
        "2024-06-03",
        "--until",
        "2024-06-04",
        "--plot",
        str(plot),
    )
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    day = next(line for line in out.splitlines() if line.startswith("2024-06-03"))
    steps, charge, discharge, idle, profit, best, pct = day.split()[1:8]
    day_start = market.hour_start_utc(48)
    rewards = slot_rewards(tmp_path, day_start, day_start + 24 * 3600)
    assert int(steps) == 288 == int(charge) + int(discharge) + int(idle)
    assert float(profit) == pytest.approx(sum(r or 0 for r in rewards) / 100, abs=0.005)
    billed = market.billed_cents_per_kwh
    spec = get_profile("da5-fit").battery
    expected = hindsight_cents(spec, billed[47], billed[48:72], 0.0, FIVE_MINUTES) / 100
    assert float(best) == pytest.approx(expected, abs=0.005)
    assert float(pct) == pytest.approx(100 * float(profit) / float(best), abs=0.1)
    partial = next(line for line in out.splitlines() if line.startswith("2024-06-04"))
    assert "not settled yet" in partial  # its last slots wait for their hour to settle
    assert re.search(r"month 2024-06: profit \$[-0-9.]+; \$[-0-9.]+ of perfect", out)
    assert plot.read_bytes()[:4] == b"\x89PNG"


def test_report_without_a_ledger_says_what_to_do(tmp_path: Path) -> None:
    config = tmp_path / "controller.toml"
    config.write_text(f'state_dir = "{tmp_path / "nothing"}"\n')
    proc = run_cli("report", "--config", str(config), "--since", "2024-06-03")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "no ledger at" in err and "state_dir" in err
