"""`[metrics]`: where the Prometheus exporters listen (the controller's; the bridge's port is
`[powerwall] metrics_port` on the same host)."""

from __future__ import annotations

from pydantic import Field, field_validator

from controller.setting_fields import Section, check_host

__all__ = ["MetricsSettings"]


class MetricsSettings(Section):
    """Prometheus endpoint."""

    enabled: bool = Field(True, description="serve /metrics")
    host: str = Field("127.0.0.1", description="bind address (0.0.0.0 exposes it to the LAN)")
    port: int = Field(9464, ge=0, le=65535, description="port (0 = any free port)")

    _host = field_validator("host")(check_host)
