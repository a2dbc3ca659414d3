"""`[homeassistant]`: the discovery adapter's one switch (discovery.py reads nothing else)."""

from __future__ import annotations

from pydantic import Field

from controller.setting_fields import Section

__all__ = ["HomeAssistantSettings"]


class HomeAssistantSettings(Section):
    """Home Assistant MQTT discovery (adapters/homeassistant/discovery.py)."""

    discovery: bool = Field(
        False,
        description="announce the controller to Home Assistant as one device (retained "
        "`homeassistant/device/…/config`, again on HA's birth message) and publish the "
        "retained `…/controller/status` its entities read after every tick",
    )
