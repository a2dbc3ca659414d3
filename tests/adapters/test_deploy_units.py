"""The shipped systemd units agree with each other and with the CLI (deploy/*.service)."""

from __future__ import annotations

import configparser
import shlex
from pathlib import Path

import pytest

from controller.cli import build_parser
from controller.settings import load_settings
from simulator.shared_data import REPO_ROOT

DEPLOY = REPO_ROOT / "deploy"


def _unit(name: str) -> configparser.RawConfigParser:
    unit = configparser.RawConfigParser(strict=False)
    unit.optionxform = str  # type: ignore[assignment,method-assign]
    unit.read(DEPLOY / name)
    return unit


def test_the_retrain_runs_as_the_controllers_user_on_its_state_dir() -> None:
    controller, retrain = (
        _unit("rtp-battery-controller.service"),
        _unit("rtp-battery-retrain.service"),
    )
    for key in ("DynamicUser", "User", "StateDirectory", "ProtectSystem"):
        assert retrain["Service"][key] == controller["Service"][key], key


def test_the_retrain_reloads_the_daemon_through_systemd() -> None:
    retrain = _unit("rtp-battery-retrain.service")["Service"]
    assert retrain["ExecStartPost"] == (
        "+/bin/systemctl try-reload-or-restart rtp-battery-controller.service"
    )
    assert "kill" in _unit("rtp-battery-controller.service")["Service"]["ExecReload"]
    assert (DEPLOY / "rtp-battery-retrain.timer").is_file()


def test_the_units_command_lines_parse_with_the_cli() -> None:
    for name in (
        "rtp-battery-controller.service",
        "rtp-battery-retrain.service",
        "rtp-battery-powerwall.service",
    ):
        argv = shlex.split(_unit(name)["Service"]["ExecStart"])
        assert Path(argv[0]).name == "rtp-battery"
        args = build_parser().parse_args(argv[1:])
        assert callable(args.func), name


def test_the_units_environment_turns_the_retrains_own_reload_off(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    value = "[]"
    assert (
        "RTP_BATTERY_RETRAIN__RELOAD_COMMAND=[]"
        in Path(DEPLOY / "rtp-battery-retrain.service").read_text()
    )
    monkeypatch.setenv("RTP_BATTERY_RETRAIN__RELOAD_COMMAND", value)
    settings = load_settings(None, state_dir=tmp_path)
    assert settings.retrain.reload_command == []
