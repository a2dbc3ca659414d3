"""`[powerwall]`: the Tesla gateway `rtp-battery bridge powerwall` drives (gateway.py opens it
from these; the bridge's service reads `poll_s` and `metrics_port`)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator

from controller.setting_fields import Section, check_host_port

__all__ = ["PowerwallSettings"]


class PowerwallSettings(Section):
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
