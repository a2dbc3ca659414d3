"""The controller's one settings model (pydantic-settings).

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
import ipaddress
import json
import os
import re
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SecretStr,
    ValidationError,
    field_validator,
    model_validator,
)
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    SettingsError,
    TomlConfigSettingsSource,
)

from controller.errors import ModelBundleError, RtpBatteryError

COMED_API_URL = "https://hourlypricing.comed.com/api"
DAY_AHEAD_FEED_URL = "https://hourlypricing.comed.com/rrtp/ServletFeed"
"""ComEd's 5-minute API and day-ahead feed: the defaults of `[comed]` (the adapter reads them
from here, so settings never import an adapter)."""


def day_ahead_url_beside(base_url: str) -> str:
    """The day-ahead feed next to a 5-minute API base URL (ComEd's, or the replay's)."""
    return base_url.rstrip("/").removesuffix("/api") + "/rrtp/ServletFeed"


CONFIG_ENV = "RTP_BATTERY_CONFIG"


class ConfigError(RtpBatteryError):
    """The configuration is invalid; the message names the field."""


class _Section(BaseModel):
    # no inf/NaN anywhere: `max_price_age_s = inf` would silently switch a guardrail off
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
_NUMERIC_LABEL = re.compile(r"^[0-9]+$")
_URL_USERINFO = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*://)?(.*)@", re.DOTALL)
REDACTED = "********"
MAX_CLIENT_ID_CHARS = 128
"""MQTT 3.1.1 only guarantees 23; brokers accept more, but not tens of thousands."""


def check_host(host: str) -> str:
    """A syntactically valid host name or IP address (never resolved: a daemon may start
    before the network, and ComEd's name does not resolve on every machine)."""
    text = host.strip("[]")
    try:
        ipaddress.ip_address(text)
        return host
    except ValueError:
        pass
    labels = text.rstrip(".").split(".")
    if not text or len(text) > 253 or not all(_HOST_LABEL.match(label) for label in labels):
        raise ValueError(f"{host!r} is not a valid host name or IP address")
    if _NUMERIC_LABEL.match(labels[-1]):  # no top-level domain is all digits (RFC 3696 2)
        raise ValueError(f"{host!r} is not a valid IP address (and not a host name)")
    return host


def check_host_port(text: str) -> str:
    """`host`, `host:port` or `[v6]:port`: a valid host (`check_host`) and port 1..65535."""
    parts = urlsplit(f"//{text}")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"{text!r} has an invalid port (1..65535)") from None
    if not parts.hostname or parts.username is not None or port == 0:
        raise ValueError(f"{text!r} is not host or host:port")
    check_host(parts.hostname)
    return text


def redact_url(url: str) -> str:
    """The URL with any `user:password@` shown as ********@ (check-config, errors, logs).

    Masks up to the last @, even one in the path: a password may hold an unescaped @ or #,
    and showing too little of a URL is harmless, showing a password is not."""
    return _URL_USERINFO.sub(lambda m: f"{m.group(1) or ''}{REDACTED}@", url, count=1)


def check_http_url(url: str) -> str:
    """An http(s) URL with a syntactically valid host and, if given, a valid port."""
    shown = redact_url(url)
    try:
        parts = urlsplit(url)
    except ValueError:
        raise ValueError(f"{shown!r} is not a valid URL") from None
    if parts.scheme not in ("http", "https"):
        raise ValueError(f"{shown!r} is not an http:// or https:// URL")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"{shown!r} has an invalid port") from None
    if not parts.hostname:
        raise ValueError(f"{shown!r} has no host")
    check_host(parts.hostname)
    if port is not None and not 1 <= port <= 65535:
        raise ValueError(f"{shown!r} has an invalid port")
    return url


MAX_TOPIC_PREFIX_BYTES = 1024
_TOPIC_FORBIDDEN = re.compile(r"[+#\x00-\x1f\x7f-\x9f]")


def check_topic_prefix(prefix: str) -> str:
    """A topic prefix the controller can append `/battery/state` etc. to, and subscribe to.

    Empty means the default. Otherwise: levels joined by "/", none empty (so no leading or
    trailing "/", no "//": an empty level is a different topic from what an owner's ACL or
    dashboard names), no wildcard + or #, no control characters, not starting with $ (the
    broker's own), at most 1024 bytes (MQTT allows 65535 for the whole topic)."""
    if not prefix:
        return prefix
    if _TOPIC_FORBIDDEN.search(prefix) or prefix.startswith("$"):
        raise ValueError(
            f"{prefix!r}: a topic prefix may not contain the wildcards + or #, a control "
            "character, or start with $ (reserved by the broker)"
        )
    if "" in prefix.split("/"):
        raise ValueError(
            f"{prefix!r}: a topic prefix is levels joined by / with none empty (no leading or "
            'trailing /, no //), e.g. "rtp-battery/home" (empty = rtp-battery/<site_id>)'
        )
    if len(prefix.encode()) > MAX_TOPIC_PREFIX_BYTES:
        raise ValueError(f"topic prefix longer than {MAX_TOPIC_PREFIX_BYTES} bytes")
    return prefix


class MqttSettings(_Section):
    """Broker connection and topics."""

    host: str = Field("127.0.0.1", description="MQTT broker host (name or IP; not resolved)")
    port: int = Field(1883, ge=1, le=65535, description="MQTT broker port (8883 for TLS)")
    username: str | None = Field(None, description="broker username (none: anonymous)")
    password: SecretStr | None = Field(None, description="broker password (never logged)")
    tls: bool = Field(False, description="connect with TLS")
    ca_file: Path | None = Field(None, description="CA certificate for TLS (default: system CAs)")
    cert_file: Path | None = Field(None, description="client certificate for mutual TLS")
    key_file: Path | None = Field(None, description="client key for mutual TLS")
    topic_prefix: str = Field(
        "",
        description="topic prefix: levels joined by /, none empty, no + # or leading $; "
        "empty = rtp-battery/<site_id>",
    )
    client_id: str = Field(
        "",
        max_length=MAX_CLIENT_ID_CHARS,
        pattern=r"^[\x21-\x7e]*$",
        description="MQTT client id (printable ASCII, at most 128 characters); empty = "
        "rtp-battery-controller-<site_id>-<a random suffix kept in state_dir>, which no other "
        "account on the broker can guess (a client connecting with the same id knocks this "
        "one off)",
    )
    keepalive_s: int = Field(60, ge=5, le=3600, description="MQTT keepalive in seconds")
    max_queued_messages: int = Field(
        100, ge=1, le=100_000, description="bound on messages queued while disconnected"
    )

    _host = field_validator("host")(check_host)
    _topic_prefix = field_validator("topic_prefix")(check_topic_prefix)

    @model_validator(mode="after")
    def _tls_files_exist(self) -> MqttSettings:
        for name in ("ca_file", "cert_file", "key_file"):
            path = getattr(self, name)
            if path is not None and not path.is_file():
                raise ValueError(f"{name} {path} does not exist")
        if (self.cert_file is None) != (self.key_file is None):
            raise ValueError("cert_file and key_file go together")
        return self


class ComedSettings(_Section):
    """ComEd Hourly Pricing API (or the simulator's compatible API)."""

    base_url: str = Field(COMED_API_URL, description="API base URL")
    publication_delay_s: int = Field(
        300,
        ge=0,
        le=3600,
        description="5min cadence: a print is assumed known this long after its interval ends "
        "(ComEd does not document it; 300 s never counts on a print that may be late; at most "
        "an hour)",
    )
    day_ahead_url: str | None = Field(
        None,
        description="day-ahead feed, for profiles that observe it; default: base_url with "
        f"/api replaced by /rrtp/ServletFeed ({DAY_AHEAD_FEED_URL})",
    )

    def resolved_day_ahead_url(self) -> str:
        """The day-ahead feed URL: set, or beside the 5-minute API (ComEd or the replay)."""
        return self.day_ahead_url or day_ahead_url_beside(self.base_url)

    @field_validator("base_url", "day_ahead_url")
    @classmethod
    def _http_url(cls, url: str | None) -> str | None:
        return None if url is None else check_http_url(url)

    connect_timeout_s: float = Field(5.0, gt=0, le=120, description="TCP connect timeout")
    read_timeout_s: float = Field(20.0, gt=0, le=300, description="read timeout per request")
    max_attempts: int = Field(3, ge=1, le=10, description="attempts per request (5xx, timeouts)")
    backoff_s: float = Field(2.0, ge=0, le=60, description="first retry delay; doubles each time")
    tick_deadline_s: float = Field(
        45,
        gt=0,
        le=600,
        description="all fetches of one tick share this budget: each request's timeout is cut "
        "to what is left, so a hanging API cannot hold a tick (or a shutdown) for minutes",
    )
    interval_stamp: Literal["end", "start"] = Field(
        "end", description="whether a print's millisUTC marks its interval's end or start"
    )
    min_prints_per_hour: int = Field(
        10, ge=1, le=12, description="prints (of 12) an hour needs to count as complete"
    )


BUNDLE_ADVICE = (
    "point [policy] model_dir (or RTP_BATTERY_POLICY__MODEL_DIR) at a model bundle: a "
    "directory with manifest.json and policy.zip, e.g. models/default"
)


class PolicySettings(_Section):
    """Which trained model decides."""

    model_dir: Path = Field(Path("models/default"), description="model bundle directory")
    profile: str | None = Field(
        None, description="MDP profile the bundle must match (default: the bundle's own)"
    )

    @field_validator("model_dir")
    @classmethod
    def _not_a_file(cls, path: Path) -> Path:
        """A file is never a bundle; a missing directory is refused where it is read
        (`checked_model_dir`), since a retrain or a test may create it later."""
        if path.exists() and not path.is_dir():
            raise ValueError(f"{path} is a file, not a bundle directory; {BUNDLE_ADVICE}")
        return path

    def checked_model_dir(self) -> Path:
        """`model_dir` if it is a directory, else a ModelBundleError naming policy.model_dir
        (rather than the NotADirectoryError or bare "manifest.json not found" of reading it)."""
        path = self.model_dir
        if not path.is_dir():
            problem = "is not a directory" if path.exists() else "does not exist"
            raise ModelBundleError(f"policy.model_dir {path} {problem}; {BUNDLE_ADVICE}")
        return path

    def resolved_profile(self) -> str:
        """The profile to serve: the configured one, or the one the bundle was trained for."""
        if self.profile:
            return self.profile
        from controller.model.bundle import read_manifest

        try:
            return read_manifest(self.checked_model_dir()).profile
        except ModelBundleError as error:
            if str(error).startswith("policy.model_dir"):
                raise
            raise ModelBundleError(f"policy.model_dir: {error}") from None


MAX_PRICE_AGE_S = 6 * 3600
MAX_BATTERY_STATE_AGE_S = 3600
"""Upper bounds of the guardrails' ages: beyond them a guardrail would be off in all but name."""


class GuardrailSettings(_Section):
    """When to refuse to trade and idle instead."""

    max_price_age_s: float = Field(
        1800,
        gt=0,
        le=MAX_PRICE_AGE_S,
        description="newest 5-minute print older than this → idle (stale_prices); at most 6 h, "
        "so a large number cannot switch the guardrail off",
    )
    max_battery_state_age_s: float = Field(
        900,
        gt=0,
        le=MAX_BATTERY_STATE_AGE_S,
        description="battery state older than this → idle (stale_battery_state); at most an "
        "hour, in which the battery could have gone from empty to full",
    )
    max_battery_state_future_s: float = Field(
        120,
        ge=0,
        le=3600,
        description="battery state stamped further in the future than this (clock skew) is "
        "refused → idle (stale_battery_state)",
    )


class BatterySettings(_Section):
    """The owner's backup reserve, and how far the battery's own report may differ from the
    profile the model was trained for."""

    reserve_percent: float = Field(
        0,
        ge=0,
        lt=100,
        description="backup reserve: never discharge below this share of the capacity (rounded "
        "up to 1/12 kWh); applied alike live and offline (core/profiles.with_reserve)",
    )

    spec_tolerance_percent: float = Field(
        10,
        ge=0,
        le=50,
        description="a state whose capacity_kwh or max_energy_per_hour_kwh differs from the "
        "profile's by more than this is refused (a real gateway reports its own, slightly "
        "different capacity); the charge must lie in [0, the profile's capacity]",
    )


class ScheduleSettings(_Section):
    """When the hourly decision runs (UTC cron; minutes after every hour)."""

    first_attempt_minute: int = Field(2, ge=0, le=30, description="first attempt, minutes past")
    retry_every_minutes: int = Field(2, ge=1, le=15, description="retry interval while incomplete")
    decide_by_minute: int = Field(
        14, ge=0, le=50, description="decide with the guardrail if prices are still incomplete"
    )
    misfire_grace_s: int = Field(
        900,
        ge=1,
        le=3600,
        description="run a late job if at most this late (at most an hour: later, its hour is "
        "over; a huge value would overflow the scheduler's date arithmetic)",
    )
    startup_wait_s: float = Field(
        30,
        ge=0,
        le=80,
        description="at start, wait this long for the broker and the retained battery state "
        "before the first tick (systemd's start timeout is 90 s)",
    )
    cadence: Literal["hour", "5min"] | None = Field(
        None,
        description="decide each hour, or each 5-minute slot (default: what the bundle's "
        "profile was trained for; set, it must be that, or the daemon refuses to start)",
    )
    decision_delay_s: int = Field(
        30,
        ge=0,
        lt=60,
        description="5min cadence: decide this long after each slot starts (the cron fires at "
        "this second of every minute, so under 60; until then the battery holds the previous "
        "slot's command, which the simulated battery does for up to 60 s past its validity)",
    )
    slot_decide_by_s: int = Field(
        150,
        ge=0,
        lt=300,
        description="5min cadence: a slot still missing inputs this long after it starts "
        "idles with the guardrail",
    )

    @model_validator(mode="after")
    def _ordered(self) -> ScheduleSettings:
        if self.decide_by_minute < self.first_attempt_minute:
            raise ValueError("decide_by_minute must not be before first_attempt_minute")
        if self.slot_decide_by_s < self.decision_delay_s:
            raise ValueError("slot_decide_by_s must not be before decision_delay_s")
        return self


class HomeAssistantSettings(_Section):
    """Home Assistant MQTT discovery (adapters/homeassistant/discovery.py)."""

    discovery: bool = Field(
        False,
        description="announce the controller to Home Assistant as one device (retained "
        "`homeassistant/device/…/config`, again on HA's birth message) and publish the "
        "retained `…/controller/status` its entities read after every tick",
    )


class PowerwallSettings(_Section):
    """`rtp-battery bridge powerwall` (adapters/powerwall/): the Tesla gateway it drives.

    No default host: the bridge never tries the gateway's usual LAN address, nor Tesla's
    cloud, on its own (the library's failover is off)."""

    host: str | None = Field(
        None, description="gateway host[:port] on your LAN (required for the bridge)"
    )

    @field_validator("host")
    @classmethod
    def _host_port(cls, host: str | None) -> str | None:
        return None if host is None else check_host_port(host)

    password: SecretStr | None = Field(
        None, description="the gateway's customer password (never logged)"
    )
    gw_pwd: SecretStr | None = Field(
        None, description="the full gateway password (QR sticker), for strategy = dispatch"
    )
    rsa_key_path: Path | None = Field(
        None, description="the paired RSA-4096 key (PEM), for strategy = dispatch (v1r)"
    )
    strategy: Literal["mode", "dispatch"] = Field(
        "mode",
        description="mode = the gateway's operation mode and reserve (local API: charge = "
        "backup, discharge = self-powered to the reserve, idle = reserve at the charge); "
        "dispatch = a timed battery power setpoint (v1r TEDAPI, paired key)",
    )
    poll_s: float = Field(30.0, ge=1, le=600, description="state poll and publish interval")
    metrics_port: int = Field(
        9465,
        ge=0,
        le=65535,
        description="the bridge's own /metrics port, on metrics.host when metrics.enabled "
        "(the controller has 9464; 0 = any free port)",
    )
    timeout_s: float = Field(10.0, gt=0, le=120, description="HTTP timeout per gateway call")
    cache_file: Path | None = Field(
        None, description="the library's login cache (default: STATE/powerwall/auth.json)"
    )


class RetrainSettings(_Section):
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


class MetricsSettings(_Section):
    """Prometheus endpoint."""

    enabled: bool = Field(True, description="serve /metrics")
    host: str = Field("127.0.0.1", description="bind address (0.0.0.0 exposes it to the LAN)")
    port: int = Field(9464, ge=0, le=65535, description="port (0 = any free port)")

    _host = field_validator("host")(check_host)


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
    if isinstance(model, type) and issubclass(model, _Section):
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
