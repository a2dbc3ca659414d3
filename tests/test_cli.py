import subprocess
import sys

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
    args = build_parser().parse_args(["train", "--prices", "p.csv", "--out", "o"])
    assert (args.steps, args.eval_every, args.learning_rate, args.profile) == (
        200_000,
        10_000,
        1e-4,
        "paper",
    )
