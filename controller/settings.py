"""The controller's one settings model (pydantic-settings), assembled from the sections their
owners define beside them (`wire/mqtt_settings.py`, `adapters/*/settings.py`,
`model/settings.py`, `app/settings.py`; the shared checks in `setting_fields.py`), and loaded.

Sources, highest priority first: explicit arguments, environment variables with the prefix
`RTP_BATTERY_` (nested with `__`, e.g. `RTP_BATTERY_MQTT__HOST`), then an optional TOML file
(`--config FILE` or `RTP_BATTERY_CONFIG`). Unknown keys are an error (with the nearest key as
"did you mean"), an error names where the bad value came from (the variable, or the file), secrets
are `SecretStr` and the user:password of a URL is masked wherever it is printed (`redact_url`),
and `check-config` prints the effective result. `deploy/controller.toml.example` lists every key.

Every number is bounded: a duration at most what its job can use (e.g. `misfire_grace_s` an
hour, a guardrail's age a few hours), so a huge value can neither overflow a timer nor switch a
guardrail off; hosts must parse (an all-numeric name must be a valid IPv4 address).
"""

from __future__ import annotations

import difflib
import json
import logging
import os
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    SettingsError,
    TomlConfigSettingsSource,
)

from controller.adapters.comed.settings import COMED_API_URL, ComedSettings
from controller.adapters.homeassistant.settings import HomeAssistantSettings
from controller.adapters.powerwall.settings import PowerwallSettings
from controller.adapters.prometheus.settings import MetricsSettings
from controller.app.settings import (
    BatterySettings,
    GuardrailSettings,
    PriceSettings,
    ScheduleSettings,
)
from controller.core.slots import SlotTiming
from controller.errors import RtpBatteryError
from controller.model.settings import PolicySettings
from controller.setting_fields import Section, redact_url
from controller.wire.mqtt_settings import MqttSettings

__all__ = [
    "COMED_API_URL",
    "CONFIG_ENV",
    "BatterySettings",
    "ComedSettings",
    "ConfigError",
    "ControllerSettings",
    "GuardrailSettings",
    "HomeAssistantSettings",
    "MetricsSettings",
    "MqttSettings",
    "PolicySettings",
    "PowerwallSettings",
    "PriceSettings",
    "RetrainSettings",
    "ScheduleSettings",
    "load_settings",
]
"""Each section's model is its owner's (the `settings.py` beside it); they are re-exported here
for the CLI, the simulator and the tests, which see the whole config."""

log = logging.getLogger(__name__)

CONFIG_ENV = "RTP_BATTERY_CONFIG"


class ConfigError(RtpBatteryError):
    """The configuration is invalid; the message names the field."""


class RetrainSettings(Section):
    """`rtp-battery retrain`: a candidate trained on recent prices, promoted only if it is not
    worse than the running bundle on the latest weeks it never saw (simulator/evaluation/
    retrain.py)."""

    history_days: int = Field(
        56, ge=21, le=400, description="days of ComEd prices to fetch, ending yesterday"
    )
    evaluation_days: int = Field(
        7, ge=1, le=60, description="the latest days: both bundles are scored there"
    )
    validation_days: int = Field(
        7, ge=1, le=60, description="the days before those: the candidate's checkpoint choice"
    )
    steps: int = Field(
        300_000, ge=1, le=100_000_000, description="training steps of the candidate (≤ 1e8)"
    )
    seed: int = Field(
        0, ge=0, le=2**32 - 1, description="the candidate's random seed (numpy's 0..2**32-1)"
    )
    margin_usd: float = Field(
        0.0,
        ge=-1000,
        le=1000,
        allow_inf_nan=False,
        description="promote when candidate >= running - margin on the evaluation days (a "
        "negative margin asks the candidate to be better by that much; within ±1000)",
    )
    fill_gap_hours: int = Field(
        3,
        ge=0,
        le=24,
        description="a run of up to this many hours without any ComEd print is filled by "
        "interpolating between the prints around it (0 = never); a longer one stops the "
        "retrain with nothing promoted",
    )
    reload_command: list[str] = Field(
        default_factory=lambda: ["systemctl", "reload", "rtp-battery-controller.service"],
        description="run after a promotion or rollback so the daemon loads the new bundle "
        "(its SIGHUP reload, through systemd); [] = do not reload",
    )


MOVED_KEY = "publication_delay_s"
"""Moved from `[comed]` to `[prices]`; the old key is still read (`_publication_delay_moved`)."""


class ControllerSettings(BaseSettings):
    """Everything the daemon needs; validated at start-up."""

    model_config = SettingsConfigDict(
        env_prefix="RTP_BATTERY_", env_nested_delimiter="__", extra="forbid"
    )

    site_id: str = Field("home", pattern=r"^[A-Za-z0-9_-]{1,64}$", description="names topics")
    state_dir: Path = Field(
        Path(os.environ.get("STATE_DIRECTORY", "/var/lib/rtp-battery")),
        description="SQLite price store and decision ledger live here",
    )
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field("INFO", description="log level")
    price_source: Literal["comed"] = Field(
        "comed", description="where prices come from (controller/registry.py)"
    )
    battery_link: Literal["mqtt"] = Field(
        "mqtt", description="how commands reach the battery (controller/registry.py)"
    )
    clock: Literal["system", "mqtt"] = Field(
        "system",
        description="where `now` comes from: system = wall clock + UTC cron; mqtt = the "
        "replay's …/sim/clock (lockstep simulation, one tick per message)",
    )
    mqtt: MqttSettings = Field(default_factory=MqttSettings)  # type: ignore[arg-type]
    comed: ComedSettings = Field(default_factory=ComedSettings)  # type: ignore[arg-type]
    policy: PolicySettings = Field(default_factory=PolicySettings)  # type: ignore[arg-type]
    guardrails: GuardrailSettings = Field(default_factory=GuardrailSettings)  # type: ignore[arg-type]
    battery: BatterySettings = Field(default_factory=BatterySettings)  # type: ignore[arg-type]
    schedule: ScheduleSettings = Field(default_factory=ScheduleSettings)  # type: ignore[arg-type]
    metrics: MetricsSettings = Field(default_factory=MetricsSettings)  # type: ignore[arg-type]
    homeassistant: HomeAssistantSettings = Field(
        default_factory=HomeAssistantSettings  # type: ignore[arg-type]
    )
    retrain: RetrainSettings = Field(default_factory=RetrainSettings)  # type: ignore[arg-type]
    powerwall: PowerwallSettings = Field(default_factory=PowerwallSettings)  # type: ignore[arg-type]
    prices: PriceSettings = Field(default_factory=PriceSettings)  # type: ignore[arg-type]

    @model_validator(mode="after")
    def _export_the_link_can_carry_out(self) -> ControllerSettings:
        """The Powerwall bridge's `mode` strategy drives the gateway's operation mode; in
        self-powered mode a Powerwall covers the home's load and exports no battery energy, so
        it cannot carry out `battery.export = "full"` (docs/HOME.md)."""
        bridge = self.powerwall.host is not None and self.powerwall.strategy == "mode"
        if bridge and self.battery.export == "full":
            raise ValueError(
                'battery.export = "full", but the Powerwall bridge\'s strategy "mode" never '
                "exports battery energy (self-powered mode covers the home's load only): set "
                'battery.export = "solar_only" or "none" (and serve a bundle trained for it), '
                'or powerwall.strategy = "dispatch"'
            )
        return self

    @model_validator(mode="after")
    def _publication_delay_moved(self) -> ControllerSettings:
        """`comed.publication_delay_s` is `prices.publication_delay_s` now: an old config's
        key still counts (with one warning saying where it moved), two that disagree are
        refused, and the old field always mirrors the new for readers not yet moved."""
        old, new = self.comed.publication_delay_s, self.prices.publication_delay_s
        if MOVED_KEY in self.comed.model_fields_set:
            if MOVED_KEY in self.prices.model_fields_set and old != new:
                raise ValueError(
                    f"comed.publication_delay_s ({old}) and prices.publication_delay_s ({new}) "
                    "disagree: the key moved to [prices]; delete it from [comed]"
                )
            log.warning(
                "comed.publication_delay_s (or RTP_BATTERY_COMED__PUBLICATION_DELAY_S) moved to "
                "[prices] publication_delay_s (RTP_BATTERY_PRICES__PUBLICATION_DELAY_S); read "
                "as %d s this time, please move it",
                old,
            )
            self.prices.publication_delay_s = old
        else:
            self.comed.publication_delay_s = new
        return self

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        """Arguments > environment > TOML file."""
        return init_settings, env_settings, TomlConfigSettingsSource(settings_cls)

    def slot_timing(self) -> SlotTiming:
        """The 5-minute cadence's timing model (core/slots.py): the same two numbers training
        used, `prices.publication_delay_s` and `schedule.decision_delay_s`."""
        return SlotTiming(self.prices.publication_delay_s, self.schedule.decision_delay_s)

    @property
    def topic_prefix(self) -> str:
        """`rtp-battery/<site_id>` unless set."""
        return self.mqtt.topic_prefix or f"rtp-battery/{self.site_id}"

    def masked(self) -> dict[str, Any]:
        """Effective config with secrets shown as ********, a URL's user:password too."""
        data = self.model_dump(mode="json")
        for key in ("base_url", "day_ahead_url"):
            if data["comed"][key] is not None:
                data["comed"][key] = redact_url(data["comed"][key])
        return data


NOT_SETTINGS_ENV = {CONFIG_ENV, "RTP_BATTERY_DATA_DIR"}
ENV_PREFIX = "RTP_BATTERY_"


def _section_fields(section: str) -> dict[str, Any] | None:
    """The fields of a `[section]`, or None when the top-level key is not a section."""
    field = ControllerSettings.model_fields.get(section)
    model = field.annotation if field is not None else None
    if isinstance(model, type) and issubclass(model, Section):
        return dict(model.model_fields)
    return None


def _setting_env_names() -> list[str]:
    """Every RTP_BATTERY_* name that sets something: a top-level key, a section, a section's key."""
    names = []
    for key in ControllerSettings.model_fields:
        names.append(f"{ENV_PREFIX}{key.upper()}")
        names += [f"{ENV_PREFIX}{key}__{sub}".upper() for sub in _section_fields(key) or {}]
    return names


def _nearest(word: str, choices: Sequence[str]) -> str | None:
    """The choice a typo most likely meant (difflib's ratio ≥ 0.6), if any."""
    close = difflib.get_close_matches(word, list(choices), n=1)
    return close[0] if close else None


def _unknown_env_vars() -> list[str]:
    """RTP_BATTERY_* variables that name no setting (a typo would otherwise do nothing), each
    with the nearest name that does."""
    known = set(_setting_env_names())
    unknown = []
    for name in os.environ:
        if not name.startswith(ENV_PREFIX) or name in NOT_SETTINGS_ENV or name.upper() in known:
            continue
        nearest = _nearest(name.upper(), sorted(known))
        unknown.append(name + (f" (did you mean {nearest}?)" if nearest else ""))
    return unknown


def _env_culprit(error: SettingsError) -> str:
    """Name the RTP_BATTERY_* variable pydantic-settings could not parse."""
    match = re.search(r'field "(\w+)"', str(error))
    field = match.group(1) if match else ""
    names = sorted(n for n in os.environ if n.upper().startswith(f"{ENV_PREFIX}{field.upper()}"))
    culprit = ", ".join(names) if names else f"{ENV_PREFIX}*"
    return f'{culprit}: {error} (a section variable holds JSON, e.g. \'{{"host": "broker"}}\')'


def _holds(value: Any, keys: Sequence[str]) -> bool:
    """Whether nested dicts `value` hold the path `keys`."""
    for key in keys:
        if not isinstance(value, dict) or key not in value:
            return False
        value = value[key]
    return True


def _env_vars_setting(loc: Sequence[str]) -> list[str]:
    """The RTP_BATTERY_* variables that set `loc` (a key, or for a section's own check any key
    of it): `…MQTT__PORT` for mqtt.port, or `…MQTT` when its JSON holds "port"."""
    found = []
    for name, text in os.environ.items():
        if not name.upper().startswith(ENV_PREFIX) or name in NOT_SETTINGS_ENV:
            continue
        parts = name[len(ENV_PREFIX) :].lower().split("__")
        if len(parts) >= len(loc):
            if parts[: len(loc)] == list(loc):
                found.append(name)
            continue
        if parts != list(loc[: len(parts)]):
            continue
        try:
            holds = _holds(json.loads(text), loc[len(parts) :])
        except ValueError:
            holds = True  # not JSON: pydantic-settings refuses it first anyway
        if holds:
            found.append(name)
    return sorted(found)


def _toml_keys(path: Path | None) -> dict[str, Any]:
    """The config file's table, or {} (no file; or it could not be read, reported elsewhere)."""
    if path is None:
        return {}
    try:
        return tomllib.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def _unknown_key_message(loc: Sequence[str]) -> str:
    """ "not a setting; did you mean 'host'?" over the keys of the section (or the top level)."""
    if len(loc) == 1:
        choices: Sequence[str] = list(ControllerSettings.model_fields)
    else:
        choices = list(_section_fields(loc[0]) or {})
    nearest = _nearest(loc[-1], choices)
    if nearest is None:
        return "not a setting (deploy/controller.toml.example lists every key)"
    return f"not a setting, did you mean {nearest!r}?"


def _problem(item: Any, path: Path | None, from_file: dict[str, Any]) -> str:
    """One validation error as `key: what is wrong (where it was set)`."""
    loc = [str(p) for p in item["loc"]]
    field = ".".join(loc) or "config"
    msg = _unknown_key_message(loc) if item["type"] == "extra_forbidden" else item["msg"]
    msg = msg.removeprefix("Value error, ")
    where = [f"from {name}" for name in _env_vars_setting(loc)]
    whole_section = len(loc) == 1 and _section_fields(loc[0]) is not None
    if path is not None and _holds(from_file, loc) and (whole_section or not where):
        where.append(f"in {path}")  # a key set by a variable too: the variable's value won
    return f"{field}: {msg}" + (f" ({', '.join(where)})" if where else "")


def load_settings(config_file: Path | None = None, **overrides: Any) -> ControllerSettings:
    """Load and validate; a ConfigError names the first bad field, what is wrong, and where it
    was set: the RTP_BATTERY_* variable, or the config file."""
    path = config_file or (Path(os.environ[CONFIG_ENV]) if os.environ.get(CONFIG_ENV) else None)
    if path is not None and not path.is_file():
        raise ConfigError(f"config file {path} not found")
    unknown = _unknown_env_vars()
    if unknown:
        raise ConfigError(
            f"unknown environment variable(s) {', '.join(sorted(unknown))}: no such "
            "setting (see deploy/controller.toml.example)"
        )
    from_file: type[ControllerSettings] = type(
        "ControllerSettingsFromFile",
        (ControllerSettings,),
        {"model_config": {**ControllerSettings.model_config, "toml_file": path}},
    )
    try:
        return from_file(**overrides)
    except SettingsError as error:  # a bad value in an environment variable, not in the file
        raise ConfigError(f"invalid environment variable: {_env_culprit(error)}") from None
    except ValidationError as error:
        table = _toml_keys(path)
        problems = [_problem(item, path, table) for item in error.errors()]
        raise ConfigError("invalid configuration: " + "; ".join(problems)) from None
    except ValueError as error:  # a TOML syntax error
        raise ConfigError(f"cannot read config file {path}: {error}") from None
