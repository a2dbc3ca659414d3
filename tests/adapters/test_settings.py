from pathlib import Path

import pytest

from controller.cli import main
from controller.settings import ConfigError, load_settings


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "controller.toml"
    path.write_text(text)
    return path


def test_unknown_key_is_rejected_by_name(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"mqtt\.hots: Extra inputs are not permitted"):
        load_settings(_write(tmp_path, '[mqtt]\nhots = "x"\n'))


def test_bad_value_names_the_field(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"mqtt\.port: Input should be less than or equal"):
        load_settings(_write(tmp_path, "[mqtt]\nport = 70000\n"))


def test_unknown_environment_variable_is_rejected(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RTP_BATTERY_GUARDRAILS__MAX_PRICE_AGE", "5")
    with pytest.raises(ConfigError, match="RTP_BATTERY_GUARDRAILS__MAX_PRICE_AGE"):
        load_settings(None)


def test_environment_overrides_the_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RTP_BATTERY_MQTT__HOST", "broker.lan")
    settings = load_settings(_write(tmp_path, '[mqtt]\nhost = "file"\nport = 1884\n'))
    assert (settings.mqtt.host, settings.mqtt.port) == ("broker.lan", 1884)


def test_example_config_documents_every_key_and_is_valid() -> None:
    import re

    from controller.settings import ControllerSettings

    example = Path(__file__).resolve().parents[2] / "deploy" / "controller.toml.example"
    text = example.read_text()
    sections = re.split(r"^\[(\w+)\]$", text, flags=re.MULTILINE)
    by_section = {"": sections[0], **dict(zip(sections[1::2], sections[2::2], strict=True))}
    for name, field in ControllerSettings.model_fields.items():
        sub = getattr(field.annotation, "model_fields", None)
        where, keys = (name, list(sub)) if sub else ("", [name])
        for key in keys:
            assert re.search(rf"^(# )?{key} = ", by_section[where], re.MULTILINE), (where, key)
    settings = load_settings(example, state_dir=Path("/tmp/x"))
    assert settings.site_id == "home"


def test_check_config_prints_masked_and_fails_with_the_field(
    tmp_path: Path, smoke_bundle: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = _write(
        tmp_path,
        f'state_dir = "{tmp_path}"\n[mqtt]\nusername = "u"\n'
        f'password = "hunter2"\n[policy]\nmodel_dir = "{smoke_bundle}"\n',
    )
    assert main(["controller", "check-config", "--config", str(good)]) == 0
    out = capsys.readouterr().out
    assert "hunter2" not in out and "**********" in out and "model bundle" in out
    bad = _write(tmp_path, "[schedule]\nretry_every_minutes = 0\n")
    assert main(["controller", "check-config", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "schedule.retry_every_minutes" in err
    assert main(["controller", "check-config", "--config", str(tmp_path / "nope.toml")]) == 2
    assert "not found" in capsys.readouterr().err


BAD_VALUES = [
    ("comed.base_url", '[comed]\nbase_url = "ftp://hourlypricing.comed.com/api"'),
    ("comed.base_url", '[comed]\nbase_url = "http://bad host/api"'),
    ("comed.base_url", '[comed]\nbase_url = "http://exa_mple..com/api"'),
    ("comed.day_ahead_url", '[comed]\nday_ahead_url = "hourlypricing.comed.com"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "rtp-battery/+/home"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "home/#"'),
    ("mqtt.client_id", f'[mqtt]\nclient_id = "{"x" * 70_000}"'),
    ("mqtt.host", '[mqtt]\nhost = "broker local"'),
    ("guardrails.max_price_age_s", "[guardrails]\nmax_price_age_s = inf"),
    ("guardrails.max_battery_state_age_s", "[guardrails]\nmax_battery_state_age_s = nan"),
    ("battery.spec_tolerance_percent", "[battery]\nspec_tolerance_percent = 90"),
]


@pytest.mark.parametrize(
    "key,toml", BAD_VALUES, ids=[f"{k}-{i}" for i, (k, _) in enumerate(BAD_VALUES)]
)
def test_values_that_would_fail_at_run_time_fail_in_the_config_naming_the_key(
    key: str, toml: str, tmp_path: Path
) -> None:
    path = tmp_path / "c.toml"
    path.write_text(toml + "\n")
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_settings(path)


def test_a_host_name_is_never_resolved(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text('[comed]\nbase_url = "https://name-that-does-not-resolve.invalid/api"\n')
    assert load_settings(path).comed.base_url.startswith("https://name-that")


def test_bad_json_in_an_env_var_is_blamed_on_the_variable_not_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "c.toml"
    path.write_text('site_id = "ok"\n')
    monkeypatch.setenv("RTP_BATTERY_MQTT", "{not json")
    with pytest.raises(ConfigError) as error:
        load_settings(path)
    assert "RTP_BATTERY_MQTT" in str(error.value) and str(path) not in str(error.value)


def test_check_config_refuses_a_state_dir_that_is_a_file(tmp_path: Path) -> None:
    from tests.conftest import run_cli

    state = tmp_path / "state"
    state.write_text("not a directory")
    path = tmp_path / "c.toml"
    path.write_text(f'state_dir = "{state}"\n')
    proc = run_cli("controller", "check-config", "--config", str(path))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and str(state) in err and "Traceback" not in err


@pytest.mark.parametrize(
    "schedule,problem",
    [
        ({"cadence": "5min", "decision_delay_s": 60}, "decision_delay_s"),
        ({"cadence": "5min", "decision_delay_s": 40, "slot_decide_by_s": 20}, "slot_decide_by_s"),
    ],
)
def test_a_5_minute_schedule_the_cron_cannot_keep_is_refused(
    schedule: dict[str, object], problem: str
) -> None:
    """The decision delay is the cron's second (0–59), and the slot's decide-by comes after it."""
    from pydantic import ValidationError

    from controller.settings import ScheduleSettings

    with pytest.raises(ValidationError, match=problem):
        ScheduleSettings.model_validate(schedule)
