from pathlib import Path

import pytest

from controller.cli import main
from controller.settings import ConfigError, load_settings


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "controller.toml"
    path.write_text(text)
    return path


def test_unknown_key_is_rejected_by_name(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"mqtt\.hots: not a setting, did you mean .host.\?"):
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

    example = Path(__file__).resolve().parents[1] / "deploy" / "controller.toml.example"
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

    from controller.app.settings import ScheduleSettings

    with pytest.raises(ValidationError, match=problem):
        ScheduleSettings.model_validate(schedule)


# --- issue 20: bounds, hosts, topic prefixes, where a bad value came from, secrets in URLs ---


def _numeric_fields() -> list[tuple[str, str, object]]:
    """(section, key, FieldInfo) of every int or float setting."""
    from controller.settings import ControllerSettings

    found = []
    for section, field in ControllerSettings.model_fields.items():
        for key, sub in getattr(field.annotation, "model_fields", {}).items():
            if sub.annotation in (int, float):
                found.append((section, key, sub))
    return found


def test_every_number_has_an_upper_bound() -> None:
    """A huge number must never pass: it overflows a timer or switches a guardrail off."""
    unbounded = [
        f"{section}.{key}"
        for section, key, info in _numeric_fields()
        if not any(hasattr(m, "le") or hasattr(m, "lt") for m in info.metadata)  # type: ignore[attr-defined]
    ]
    assert not unbounded


HUGE_VALUES = [
    ("schedule.misfire_grace_s", "[schedule]\nmisfire_grace_s = 1e14"),
    ("guardrails.max_price_age_s", "[guardrails]\nmax_price_age_s = 1e308"),
    ("guardrails.max_battery_state_age_s", "[guardrails]\nmax_battery_state_age_s = 1e308"),
    ("comed.publication_delay_s", "[comed]\npublication_delay_s = 1000000000"),
    ("prices.publication_delay_s", "[prices]\npublication_delay_s = 1000000000"),
    ("retrain.steps", "[retrain]\nsteps = 1000000000000"),
    ("retrain.seed", "[retrain]\nseed = 1099511627776"),
    ("retrain.margin_usd", "[retrain]\nmargin_usd = 1e300"),
    ("metrics.host", '[metrics]\nhost = "999.1.1.1"'),
    ("mqtt.host", '[mqtt]\nhost = "1.2.300"'),
    ("powerwall.host", '[powerwall]\nhost = "gw.lan:99999"'),
    ("powerwall.host", '[powerwall]\nhost = "gw lan"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "/"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "/home"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "home/"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "rtp//home"'),
    ("mqtt.topic_prefix", '[mqtt]\ntopic_prefix = "rtp\\u0001home"'),
]


@pytest.mark.parametrize(
    "key,toml", HUGE_VALUES, ids=[f"{k}-{i}" for i, (k, _) in enumerate(HUGE_VALUES)]
)
def test_out_of_range_values_and_bad_hosts_are_refused_naming_the_key_and_file(
    key: str, toml: str, tmp_path: Path
) -> None:
    path = _write(tmp_path, toml + "\n")
    with pytest.raises(ConfigError) as error:
        load_settings(path)
    assert f"{key}: " in str(error.value) and f"(in {path})" in str(error.value)


@pytest.mark.parametrize(
    "toml",
    [
        '[metrics]\nhost = "0.0.0.0"',
        '[metrics]\nhost = "::"',
        '[mqtt]\nhost = "[::1]"',
        '[mqtt]\nhost = "broker.lan"',
        '[mqtt]\ntopic_prefix = "rtp-battery/my home"',
        '[powerwall]\nhost = "192.168.1.5:8443"',
        '[powerwall]\nhost = "[fe80::1]:443"',
        "[schedule]\nmisfire_grace_s = 3600\n[guardrails]\nmax_price_age_s = 21600",
        "[retrain]\nmargin_usd = -1000\nseed = 4294967295",
    ],
)
def test_values_at_the_bounds_and_valid_hosts_pass(toml: str, tmp_path: Path) -> None:
    load_settings(_write(tmp_path, toml + "\n"))


def test_a_bad_environment_value_is_blamed_on_the_variable_not_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _write(tmp_path, "")
    monkeypatch.setenv("RTP_BATTERY_MQTT__PORT", "abc")
    with pytest.raises(ConfigError) as error:
        load_settings(path)
    message = str(error.value)
    assert "mqtt.port" in message and "RTP_BATTERY_MQTT__PORT" in message
    assert str(path) not in message
    monkeypatch.delenv("RTP_BATTERY_MQTT__PORT")
    monkeypatch.setenv("RTP_BATTERY_MQTT", '{"port": 70000}')  # a whole section, as JSON
    with pytest.raises(ConfigError, match=r"mqtt\.port: .*\(from RTP_BATTERY_MQTT\)"):
        load_settings(path)


def test_a_value_the_variable_overrides_is_not_blamed_on_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _write(tmp_path, "[mqtt]\nport = 1884\n")
    monkeypatch.setenv("RTP_BATTERY_MQTT__PORT", "0")
    with pytest.raises(ConfigError) as error:
        load_settings(path)
    assert "(from RTP_BATTERY_MQTT__PORT)" in str(error.value) and str(path) not in str(error.value)


@pytest.mark.parametrize(
    "toml,expected",
    [
        ('[mqtt]\nhots = "x"', r"mqtt\.hots: not a setting, did you mean 'host'\?"),
        ("[guardrails]\nmax_price_age = 60", r"did you mean 'max_price_age_s'\?"),
        ("[mqt]\nhost = 'x'", r"mqt: not a setting, did you mean 'mqtt'\?"),
        ('statedir = "/tmp/x"', r"statedir: not a setting, did you mean 'state_dir'\?"),
        ("[mqtt]\nzzzzzz = 1", r"mqtt\.zzzzzz: not a setting \(deploy/controller\.toml\.example"),
    ],
)
def test_an_unknown_key_gets_the_nearest_one(toml: str, expected: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=expected):
        load_settings(_write(tmp_path, toml + "\n"))


def test_an_unknown_variable_gets_the_nearest_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RTP_BATTERY_GUARDRAILS__MAX_PRICE_AGE", "60")
    expected = r"did you mean RTP_BATTERY_GUARDRAILS__MAX_PRICE_AGE_S\?"
    with pytest.raises(ConfigError, match=expected):
        load_settings(None)


def test_redact_url_masks_the_user_and_password() -> None:
    from controller.setting_fields import redact_url

    assert redact_url("https://u:hunter2@comed.example/api") == "https://********@comed.example/api"
    assert redact_url("https://token@comed.example/api") == "https://********@comed.example/api"
    assert redact_url("https://u:p@ss@comed.example/api") == "https://********@comed.example/api"
    assert redact_url("https://comed.example/api") == "https://comed.example/api"


def test_a_password_in_a_bad_url_is_not_in_the_error(tmp_path: Path) -> None:
    path = _write(tmp_path, '[comed]\nbase_url = "https://u:hunter2@comed.example:99999/api"\n')
    with pytest.raises(ConfigError, match=r"comed\.base_url") as error:
        load_settings(path)
    assert "hunter2" not in str(error.value) and "********@comed.example" in str(error.value)


def test_check_config_masks_a_password_in_the_comed_url(
    tmp_path: Path, smoke_bundle: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _write(
        tmp_path,
        f'state_dir = "{tmp_path}"\n[policy]\nmodel_dir = "{smoke_bundle}"\n'
        '[comed]\nbase_url = "https://u:hunter2@comed.example/api"\n'
        'day_ahead_url = "https://u:hunter3@comed.example/feed"\n',
    )
    assert main(["controller", "check-config", "--config", str(path)]) == 0
    out = capsys.readouterr().out
    assert "hunter2" not in out and "hunter3" not in out
    assert '"base_url": "https://********@comed.example/api"' in out


def test_check_config_says_a_missing_state_dir_is_missing_not_ok(
    tmp_path: Path, smoke_bundle: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The daemon creates it at start (instance_lock: check_state_dir(create=True)); check-config
    must not create it (it may run as another user), nor call it ok."""
    state = tmp_path / "not-yet" / "state"
    path = _write(tmp_path, f'state_dir = "{state}"\n[policy]\nmodel_dir = "{smoke_bundle}"\n')
    assert main(["controller", "check-config", "--config", str(path)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("state dir"))
    assert "missing" in line and "creates it at start" in line and ": ok" not in line
    assert not state.exists()


def test_a_model_dir_that_is_a_file_is_a_config_error_naming_the_variable(tmp_path: Path) -> None:
    from tests.conftest import run_cli

    afile = tmp_path / "bundle"
    afile.write_text("not a bundle")
    path = _write(tmp_path, f'state_dir = "{tmp_path}"\n')
    proc = run_cli(
        "controller", "check-config", "--config", str(path),
        env={"RTP_BATTERY_POLICY__MODEL_DIR": str(afile)},
    )  # fmt: skip
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2 and "Traceback" not in err, err
    assert "policy.model_dir" in err and "RTP_BATTERY_POLICY__MODEL_DIR" in err
    assert "is a file, not a bundle directory" in err and str(path) not in err


@pytest.mark.parametrize("bundle", ["missing", "empty"])
def test_a_missing_bundle_names_policy_model_dir(
    bundle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    model_dir = tmp_path / bundle
    if bundle == "empty":
        model_dir.mkdir()
    path = _write(tmp_path, f'state_dir = "{tmp_path}"\n[policy]\nmodel_dir = "{model_dir}"\n')
    assert main(["controller", "check-config", "--config", str(path)]) == 2
    err = capsys.readouterr().err
    assert "policy.model_dir" in err and str(model_dir) in err


def test_a_missing_bundle_with_the_profile_set_names_policy_model_dir_at_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """With [policy] profile set the bundle is first read by the daemon's build (not by
    resolved_profile): its error must name policy.model_dir too."""
    model_dir = tmp_path / "missing"
    path = _write(
        tmp_path,
        f'state_dir = "{tmp_path}"\n[policy]\nmodel_dir = "{model_dir}"\nprofile = "da"\n',
    )
    argv = ["controller", "decide-once", "--dry-run", "--config", str(path), "--charge-kwh", "0"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"policy.model_dir {model_dir} does not exist" in err
