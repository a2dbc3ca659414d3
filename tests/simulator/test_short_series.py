"""Price files too short for their use (issue item 9): `evaluate` once crashed with IndexError
and `train` trained on 2 hours without a word. Each case is a real cut of the shared ComEd
file on disk, run through the CLI entry point; the error names the file, the hours it has and
the hours needed."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from controller.cli import main
from controller.core.market import Market, Period
from controller.errors import PriceSeriesTooShortError
from controller.price_files import load_price_file
from simulator.evaluation.evaluate import evaluate
from simulator.training.agents import AgentRun, train_agent
from simulator.training.train import MIN_TRAINING_HOURS, TrainConfig, train
from tests.conftest import random_series


def _first_rows(source: Path, rows: int, out: Path) -> Path:
    lines = source.read_text(encoding="utf-8").splitlines(keepends=True)
    out.write_text("".join(lines[: rows + 1]), encoding="utf-8")
    return out


def test_evaluate_on_fewer_rows_than_the_observation_names_file_rows_and_need(
    comed_rt_2024_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from controller.core.profiles import get_profile

    short = _first_rows(comed_rt_2024_csv, 30, tmp_path / "thirty.csv")
    with pytest.raises(PriceSeriesTooShortError) as error:
        evaluate([short], [], get_profile("paper"))
    assert (error.value.hours_found, error.value.hours_needed) == (30, 49)
    assert str(short) in str(error.value)
    assert main(["evaluate", "--prices", str(short)]) == 2
    err = capsys.readouterr().err
    assert "thirty.csv" in err and "30 hours" in err and "49" in err
    just_enough = _first_rows(comed_rt_2024_csv, 49, tmp_path / "forty_nine.csv")
    assert main(["evaluate", "--prices", str(just_enough)]) == 0  # one decided hour scores


def test_sb3_train_on_50_rows_is_refused_before_any_training(
    comed_rt_2024_csv: Path, tmp_path: Path
) -> None:
    short = _first_rows(comed_rt_2024_csv, 50, tmp_path / "fifty.csv")
    out = tmp_path / "bundle"
    with pytest.raises(PriceSeriesTooShortError) as error:
        train(TrainConfig(prices=short, out=out, steps=200, eval_every=100, progress=False))
    assert (error.value.hours_found, error.value.hours_needed) == (50, 48 + MIN_TRAINING_HOURS)
    assert str(short) in str(error.value)
    assert not out.exists(), "a bundle directory was created for a refused run"


@pytest.mark.parametrize("rows", [30, 50])
def test_fast_train_from_the_cli_on_a_short_file_exits_2_naming_the_file(
    rows: int, comed_rt_2024_csv: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = _first_rows(comed_rt_2024_csv, rows, tmp_path / f"rows{rows}.csv")
    out = tmp_path / "bundle"
    args = ["train", "--profile", "hist", "--prices", str(short), "--out", str(out)]
    assert main([*args, "--steps", "200", "--eval-every", "100", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"rows{rows}.csv" in err and f"{rows} hours of prices" in err
    assert "Traceback" not in err and not (out / "manifest.json").exists()


def test_training_on_less_than_a_week_warns_and_names_the_file(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from controller.price_files import save_price_file

    path = tmp_path / "six_days.csv"
    save_price_file(path, random_series(48 + 6 * 24, seed=3))
    series = load_price_file(path)
    market = Market(series, name=series.name)
    six_days = Period(market, 48, len(series))
    run = AgentRun("paper", six_days, six_days, seed=0, steps=300, eval_every=300)
    with caplog.at_level(logging.WARNING, logger="simulator.training.train"):
        train_agent(run, tmp_path / "bundle")
    assert any("under a week" in r.message and str(path) in r.message for r in caplog.records)
