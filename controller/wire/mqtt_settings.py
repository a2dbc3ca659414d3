"""`[mqtt]`: the broker connection and topics every MQTT party uses (the controller's bus, the
Powerwall bridge, the simulated battery, the replay), so it lives on the wire beside the one
client factory (topics.make_client); docs/ARCHITECTURE.md."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, SecretStr, field_validator, model_validator

from controller.setting_fields import (
    MAX_CLIENT_ID_CHARS,
    Section,
    check_host,
    check_topic_prefix,
)

__all__ = ["MqttSettings"]


class MqttSettings(Section):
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
