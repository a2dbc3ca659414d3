"""docs/RUN_BY_HAND.md stays true to the program: its config passes `controller check-config`
(a real process), it names the commands a user runs, and every option it mentions, in prose
too, belongs to one of them. Its commands themselves are run or parsed with every other page's
by tests/test_docs_commands.py."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "RUN_BY_HAND.md"
COMMAND = re.compile(r"rtp-battery((?: [a-z][a-z-]*)+)((?: +(?:--[a-z-]+|[^\s`-][^\s`]*))*)")


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", PAGE.read_text(encoding="utf-8"), re.DOTALL)


def _commands() -> list[tuple[list[str], list[str]]]:
    """(sub-command words, options) of each `rtp-battery …` the page names, prose included;
    a shell line continued with a backslash is one command."""
    text = PAGE.read_text(encoding="utf-8").replace("\\\n", " ")
    found = []
    for match in COMMAND.finditer(text):
        words = match.group(1).split()
        options = re.findall(r"(?<!\S)--[a-z][a-z-]*", match.group(2))
        found.append((words, options))
    return found


def _help(capsys: pytest.CaptureFixture[str], *words: str) -> str:
    with pytest.raises(SystemExit) as done:
        main([*words, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def test_the_page_names_the_commands_a_user_runs() -> None:
    names = {" ".join(words) for words, _ in _commands()}
    assert {
        "prices import",
        "controller check-config",
        "simulator comed-api",
        "simulator battery",
        "controller decide-once",
        "controller run",
    } <= names


def test_its_config_passes_check_config(tmp_path: Path) -> None:
    (config,) = _blocks("toml")
    (tmp_path / "try" / "state").mkdir(parents=True)
    (tmp_path / "try" / "controller.toml").write_text(config)
    (tmp_path / "models").symlink_to(ROOT / "models")  # the page runs from the checkout
    proc = subprocess.run(
        [sys.executable, "-m", "controller.cli", "controller", "check-config", "--config",
         "try/controller.toml"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    out, err = proc.stdout, proc.stderr
    assert proc.returncode == 0, err
    assert "model bundle models/default: ok" in out and "cadence: 5min" in out
    assert '"port": 1884' in out and '"base_url": "http://127.0.0.1:8089/api"' in out


def test_every_option_it_mentions_belongs_to_a_command_it_names(
    capsys: pytest.CaptureFixture[str],
) -> None:
    helps = " ".join(_help(capsys, *words[:2]) for words, _ in _commands())
    mentioned = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", PAGE.read_text(encoding="utf-8")))
    assert mentioned and {option for option in mentioned if option not in helps} == set()
