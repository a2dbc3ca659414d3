import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import build_parser


@pytest.mark.parametrize("argv", [[], ["train"], ["evaluate"], ["prices", "fetch"]])
def test_every_command_has_help(argv: list[str]) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "controller.cli", *argv, "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "usage: rtp-battery" in result.stdout and len(result.stdout) > 200


def test_train_defaults_are_the_paper_protocol() -> None:
    from controller.core.profiles import get_profile

    args = build_parser().parse_args(["train", "--prices", "p.csv", "--out", "o"])
    assert (args.steps, args.eval_every, args.learning_rate, args.profile) == (
        200_000,
        10_000,
        None,  # the profile's: the paper's 1e-4
        "paper",
    )
    assert get_profile("paper").training.learning_rate == 1e-4


def test_fast_training_and_evaluation_of_a_day_ahead_agent_from_the_cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from controller.cli import main
    from controller.core.timestamps import format_iso_utc
    from controller.model.bundle import read_manifest
    from controller.price_files import save_price_file
    from tests.conftest import random_series

    prices = tmp_path / "prices.csv"
    series = random_series(24 * 14, 8)
    save_price_file(prices, series)
    validate_from = series.hour_start_utc(24 * 10)
    out = tmp_path / "da"
    common = ["--prices", str(prices), "--day-ahead", "same"]
    budget = ["--steps", "1500", "--eval-every", "500", "--no-progress"]
    validation = ["--validate-from", format_iso_utc(validate_from)]
    train = ["train", "--profile", "da", *common, "--out", str(out), *budget, *validation]
    assert main(train) == 0
    manifest = read_manifest(out)
    assert (
        manifest.profile == "da"
        and manifest.hyperparameters["trainer"] == "simulator.training.fast_dqn"
    )
    assert manifest.evaluation["validation_period"].endswith(f"{format_iso_utc(validate_from)}:]")
    assert main(["evaluate", *common, "--models", str(out), "--profile", "da"]) == 0
    table = capsys.readouterr().out
    assert "baseline: day_ahead_mpc" in table and "model: da" in table
    missing = ["evaluate", "--prices", str(prices), "--models", str(out), "--profile", "da"]
    assert main(missing) == 2
    assert "observes day-ahead prices" in capsys.readouterr().err
