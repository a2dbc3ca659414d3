"""The 5-minute agent: its observation, its table, and a real (short) training run whose bundle
the daemon's loader reads and whose offline twin decides as the table says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.core.intra_hour import IntraHourMarket, SlotView, slot_rollout
from controller.core.nowcast import nowcast_mpc
from controller.core.profiles import get_profile
from controller.core.slot_observation import DA5_OBSERVATION, SlotObservationBuilder
from controller.model.loader import Sb3DqnPolicy
from simulator.training.fast_dqn import greedy_actions
from simulator.training.slot_agents import SlotAgentRun, train_slot_agent
from simulator.training.slot_table import build_slot_table, slot_policy_decide
from tests.intra_hour_market import spiky_market

PROFILE = get_profile("da5")


def _builder(market: IntraHourMarket) -> SlotObservationBuilder:
    return SlotObservationBuilder(DA5_OBSERVATION, PROFILE.battery)


def test_rows_match_the_feature_names_and_hide_unknown_prints() -> None:
    market = spiky_market()
    rows = _builder(market).build_levels(SlotView(market, 60, 4, 1))
    names = DA5_OBSERVATION.features()
    assert rows.shape == (66, len(names)) and np.isfinite(rows).all()
    known = [names.index(f"print_known_slot_{k}") for k in range(12)]
    assert list(rows[0, known]) == [1.0] * 3 + [0.0] * 9
    charge = names.index("charge_fraction")
    assert rows[-1, charge] == 1.0 and rows[0, charge] == 0.0
    prints = market.prints_cents_per_kwh.copy()
    prints[60, 3:] += 50.0  # not yet known at slot 4 with one print of latency
    changed = IntraHourMarket(
        market.start_utc, prints, market.billed_cents_per_kwh, market.day_ahead
    )
    again = _builder(changed).build_levels(SlotView(changed, 60, 4, 1))
    np.testing.assert_array_equal(rows, again)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[SlotAgentRun, Path]:
    market = spiky_market(hours=120, seed=5)
    run = SlotAgentRun("da5", market, (48, 90), (90, 120), seed=1, steps=3000, eval_every=1000)
    out = tmp_path_factory.mktemp("da5")
    train_slot_agent(run, out)
    return run, out


def test_the_bundle_loads_and_the_table_equals_the_slot_by_slot_rollout(
    trained: tuple[SlotAgentRun, Path],
) -> None:
    run, out = trained
    policy = Sb3DqnPolicy.load(out, PROFILE)
    assert policy.manifest.observation.version == "da5-v1"
    market = run.market
    table = build_slot_table(run.builder(), market, *run.validation_hours)
    actions, table_cents = table.greedy_states(greedy_actions(policy, table))
    decide = slot_policy_decide(run.builder(), policy.forward)
    rolled = slot_rollout(market, PROFILE.battery, decide, *run.validation_hours)
    np.testing.assert_array_equal(rolled.actions.ravel(), actions)
    assert rolled.profit_cents == pytest.approx(table_cents, abs=1e-6)


def test_an_untrained_plan_hint_agent_is_nowcast_mpc(trained: tuple[SlotAgentRun, Path]) -> None:
    run, out = trained
    market = run.market
    untrained = SlotAgentRun("da5", market, (48, 90), (90, 120), seed=2, steps=1, eval_every=1)
    train_slot_agent(untrained, out.parent / "untrained")
    policy = Sb3DqnPolicy.load(out.parent / "untrained", PROFILE)
    decide = slot_policy_decide(untrained.builder(), policy.forward)
    agent = slot_rollout(market, PROFILE.battery, decide, 90, 120)
    planner = slot_rollout(market, PROFILE.battery, nowcast_mpc(PROFILE.battery), 90, 120)
    np.testing.assert_array_equal(agent.actions, planner.actions)


def test_overlapping_train_and_validation_hours_are_refused() -> None:
    with pytest.raises(ValueError, match="not overlap"):
        SlotAgentRun("da5", spiky_market(), (48, 80), (70, 96), seed=0)
    with pytest.raises(ValueError, match="decides hours"):
        _ = SlotAgentRun("da", spiky_market(), (48, 70), (70, 96), seed=0).profile_spec


def test_the_cli_trains_and_evaluates_a_5_minute_agent_from_files(tmp_path: Path) -> None:
    import json
    import subprocess
    import sys

    from controller.core.prices import HourlyPriceSeries
    from controller.core.print_series import PrintSeries
    from controller.price_files import save_price_file, save_print_file

    market = spiky_market(hours=120, seed=7)
    prints = PrintSeries(market.start_utc + 300, market.prints_cents_per_kwh.ravel())
    save_print_file(tmp_path / "prints.csv", prints)
    assert market.day_ahead is not None
    save_price_file(
        tmp_path / "da.csv",
        HourlyPriceSeries(market.start_utc, market.day_ahead.prices_cents_per_kwh),
    )

    def cli(*args: str) -> str:
        done = subprocess.run(
            [sys.executable, "-m", "controller.cli", *args],
            capture_output=True,
            text=True,
            check=False,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr
        return done.stdout

    common = ("--prices", "prints.csv", "--day-ahead", "da.csv")
    out = cli(
        "train",
        "--profile",
        "da5",
        *common,
        "--validate-from",
        "2024-06-04T05:00:00Z",
        "--steps",
        "2000",
        "--eval-every",
        "1000",
        "--out",
        "m",
        "--no-progress",
    )
    assert "5-minute slots" in out
    cli("evaluate", *common, "--models", "m", "--json", "r.json")
    report = json.loads((tmp_path / "r.json").read_text())
    names = [e["name"] for e in report["series"][0]["entries"]]
    assert names == [
        "day_ahead_mpc (hourly)",
        "nowcast_mpc last",
        "nowcast_mpc last_day_ahead",
        "m",
    ]
    assert report["profile"] == "da5"


@pytest.mark.parametrize("command", [("check-config",), ("decide-once", "--dry-run")])
def test_the_daemon_follows_a_5_minute_bundle_and_refuses_an_hourly_cadence(
    trained: tuple[SlotAgentRun, Path], tmp_path: Path, command: tuple[str, ...]
) -> None:
    from tests.conftest import run_cli

    _, bundle = trained
    config = tmp_path / "controller.toml"
    base = (
        f'site_id = "t"\nstate_dir = "{tmp_path / "state"}"\n[policy]\nmodel_dir = "{bundle}"\n'
        '[mqtt]\nhost = "127.0.0.1"\nport = 1\n[comed]\nbase_url = "http://127.0.0.1:9/api"\n'
    )
    config.write_text(base + '[schedule]\ncadence = "hour"\n')
    proc = run_cli("controller", *command, "--config", str(config))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert "every 5-minute slot" in err and 'cadence = "5min"' in err
    if command == ("check-config",):
        for schedule in ("", '[schedule]\ncadence = "5min"\n'):  # the bundle's, or said so
            config.write_text(base + schedule)
            proc = run_cli("controller", *command, "--config", str(config))
            out, err = proc.communicate(timeout=120)
            assert proc.returncode == 0, err
            assert "cadence: 5min (" in out
