"""The owner's export rule and grid charging in the config: the served bundle must have been
trained for them, and the Powerwall bridge's mode strategy cannot export battery energy."""

from __future__ import annotations

from pathlib import Path

import pytest

from controller.cli import main
from controller.errors import ModelBundleError
from tests.conftest import write_toml

MODELS = Path(__file__).resolve().parents[1] / "models"


def _config(tmp_path: Path, model: str, **battery: object) -> Path:
    return write_toml(
        tmp_path / "c.toml",
        {"state_dir": str(tmp_path / "state")},
        policy={"model_dir": str(MODELS / model)},
        battery=battery,  # type: ignore[arg-type]
    )


@pytest.mark.parametrize(
    ("model", "battery", "refused"),
    [
        ("default", {}, False),  # nothing behind the meter: export full, as trained
        ("default", {"export": "full"}, False),
        ("default", {"export": "none"}, True),  # an arbitrage bundle cannot plan a home
        ("da5-home", {}, False),  # its own rule: export none
        ("da5-home", {"export": "none", "grid_charging": True}, False),
        ("da5-home", {"export": "solar_only"}, True),
        ("da5-home", {"grid_charging": False}, True),
    ],
)
def test_the_served_bundle_must_be_trained_for_the_owners_rules(
    tmp_path: Path, model: str, battery: dict[str, object], refused: bool
) -> None:
    from controller.daemon import served_profile
    from controller.settings import load_settings

    settings = load_settings(_config(tmp_path, model, **battery))
    if refused:
        with pytest.raises(ModelBundleError, match=r"\[battery\] asks for export"):
            served_profile(settings)
    else:
        assert served_profile(settings).name in ("da5-model", "da5-home")


def test_the_daemon_and_the_replay_refuse_the_offline_hourly_home_bundle(tmp_path: Path) -> None:
    from controller.core.profiles import get_profile
    from controller.daemon import served_profile
    from controller.settings import load_settings
    from simulator.world.replay_config import ReplayConfig

    settings = load_settings(_config(tmp_path, "da-home"))
    with pytest.raises(ModelBundleError, match=r"da-home decides whole hours offline.*da5-home"):
        served_profile(settings)
    with pytest.raises(ValueError, match="the replay runs on ComEd's live or replayed prints"):
        ReplayConfig(None, get_profile("da-home"), None, "p", 0, 1, Path("l"))  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("model", "said"),
    [("da-home", "decides whole hours offline"), ("da5-home", "simulator replay --load FILE")],
)
def test_the_demo_refuses_a_home_bundle_before_any_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], model: str, said: str
) -> None:
    summary = tmp_path / "summary.json"
    args = ["demo", "--model", str(MODELS / model), "--prices", "synthetic", "--days", "1"]
    assert main([*args, "--summary", str(summary), "--no-progress"]) == 2
    assert said in capsys.readouterr().err
    assert not summary.exists()


def test_check_config_refuses_export_full_with_the_bridges_mode_strategy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = write_toml(
        tmp_path / "c.toml",
        {"state_dir": str(tmp_path / "state")},
        battery={"export": "full"},
        powerwall={"host": "127.0.0.1:8443", "strategy": "mode"},
    )
    assert main(["controller", "check-config", "--config", str(path)]) == 2
    assert 'strategy "mode" never exports battery energy' in capsys.readouterr().err
    path = write_toml(
        tmp_path / "d.toml",
        {"state_dir": str(tmp_path / "state")},
        battery={"export": "solar_only"},
        powerwall={"host": "127.0.0.1:8443", "strategy": "mode"},
    )
    from controller.settings import load_settings

    assert load_settings(path).battery.export == "solar_only"
