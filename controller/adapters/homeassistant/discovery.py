"""Home Assistant MQTT discovery: one device, its entities reading the controller's status.

Device form (one retained message for the whole device): `homeassistant/device/<id>/config`
with `dev` (the device), `o` (origin: this software), `avty` (the controller's availability,
the daemon's last will) and `cmps`, one component per entity. Every entity reads the retained
status topic (`…/controller/status`, `controller/app/status.py`) through a `value_template`, so one
message per tick updates all of them. An empty retained payload on the config topic removes the
device (`rtp-battery controller discovery --remove`); Home Assistant's birth message
(`homeassistant/status` = `online`) makes the daemon publish the config again, as HA asks.
This package knows no MQTT client: `Announcement` says what to publish on every connect and when
to publish it again, and the registry puts it on the controller's session.

Prices are in **USD/kWh**, the unit HA's Energy dashboard needs for a price entity (HA's own
ComEd sensor reports cents, which breaks its cost sums), and they are named for what they are:
the last *complete* hour's billed mean, and the current hour's running mean of the prints so
far — never the last hour shown as the current one. Profits are USD, mark-to-market, for the
Chicago day and month (ComEd's billing calendar). The owner's mode is a select: it shows the
mode in force (`…/controller/mode`) and sends the chosen one to `…/controller/mode/set`.

Each component carries its own `qos` (1): Home Assistant 2025.4 does not apply a device-level
`qos` to the components, so it subscribed and sent the mode at QoS 0. Each also names its
entity id (`object_id`, which HA before 2025.10 reads, and `default_entity_id`, which 2025.10 on
reads; a discovery payload's unknown keys are dropped, not refused), and no two names slugify
to the same id: "Battery charge" and "Battery charge (%)" both became `…_battery_charge`, so HA
named the second `…_battery_charge_2`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from controller import __version__
from controller.core.owner_mode import MODE_NAMES

__all__ = [
    "BIRTH_TOPIC",
    "ENTITIES",
    "HOME_ENTITIES",
    "Announcement",
    "ModeTopics",
    "announcement",
    "config_topic",
]

DISCOVERY_PREFIX = "homeassistant"
BIRTH_TOPIC = f"{DISCOVERY_PREFIX}/status"
QOS = 1
"""Per component (see above): the status and mode are retained QoS 1 publishes, and a
mode request must reach the controller once the broker took it."""
EXPIRE_AFTER_S = 7200
"""An entity whose status has not come for two hours shows as unavailable: the daemon publishes
it at every tick (every minute at 5 minutes, at the attempt minutes of each hour hourly), and a
stuck daemon that still holds its MQTT session would otherwise leave old values up."""


@dataclass(frozen=True)
class Entity:
    """One component of the device: what it shows and where its value is in the status."""

    key: str
    platform: str
    name: str
    field: str
    unit: str | None = None
    device_class: str | None = None
    state_class: str | None = None
    options: tuple[str, ...] = ()
    icon: str | None = None
    resets: str | None = None
    """The status field holding when a `total` last restarted (HA's `last_reset`)."""


ENTITIES = (
    Entity(
        "price_last_hour",
        "sensor",
        "ComEd price, last complete hour",
        "price_last_hour_usd_per_kwh",
        "USD/kWh",
        state_class="measurement",
        icon="mdi:cash-clock",
    ),
    Entity(
        "price_hour_so_far",
        "sensor",
        "ComEd price, this hour so far",
        "price_hour_so_far_usd_per_kwh",
        "USD/kWh",
        state_class="measurement",
        icon="mdi:cash-fast",
    ),
    Entity(
        "day_ahead_price",
        "sensor",
        "Day-ahead price, this hour",
        "day_ahead_usd_per_kwh",
        "USD/kWh",
        state_class="measurement",
        icon="mdi:calendar-clock",
    ),
    Entity(
        "action",
        "sensor",
        "Battery action",
        "action",
        device_class="enum",
        options=("idle", "charge", "discharge"),
        icon="mdi:battery-sync",
    ),
    Entity("reason", "sensor", "Reason for the action", "reason", icon="mdi:comment-question"),
    Entity(
        "charge_kwh",
        "sensor",
        "Battery charge",
        "charge_kwh",
        "kWh",
        device_class="energy_storage",
        state_class="measurement",
    ),
    Entity(
        "charge_percent",
        "sensor",
        "Battery state of charge",
        "charge_percent",
        "%",
        device_class="battery",
        state_class="measurement",
    ),
    Entity(
        "profit_today",
        "sensor",
        "Profit today (mark to market)",
        "profit_today_usd",
        "USD",
        device_class="monetary",
        state_class="total",
        resets="day_start_utc",
    ),
    Entity(
        "profit_month",
        "sensor",
        "Profit this month (mark to market)",
        "profit_month_usd",
        "USD",
        device_class="monetary",
        state_class="total",
        resets="month_start_utc",
    ),
)


HOME_ENTITIES = (
    Entity(
        "home_load",
        "sensor",
        "Home load, last 5 minutes",
        "home_load_kw",
        "kW",
        device_class="power",
        state_class="measurement",
        icon="mdi:home-lightning-bolt",
    ),
    Entity(
        "home_solar",
        "sensor",
        "Home solar, last 5 minutes",
        "home_pv_kw",
        "kW",
        device_class="power",
        state_class="measurement",
        icon="mdi:solar-power",
    ),
    Entity(
        "savings_today",
        "sensor",
        "Bill savings today (mark to market)",
        "savings_today_usd",
        "USD",
        device_class="monetary",
        state_class="total",
        resets="day_start_utc",
    ),
    Entity(
        "savings_month",
        "sensor",
        "Bill savings this month (mark to market)",
        "savings_month_usd",
        "USD",
        device_class="monetary",
        state_class="total",
        resets="month_start_utc",
    ),
)
"""A battery behind the meter (docs/HOME.md): the home's metered power (the mean of the last
5-minute read the battery reported) and what the battery saved on the supply charge, which for
a home profile is its profit marked to market."""


def device_id(site_id: str) -> str:
    """The device's id in HA (and its config topic's node id)."""
    return f"rtp_battery_{site_id}"


def config_topic(site_id: str) -> str:
    """`homeassistant/device/<id>/config`."""
    return f"{DISCOVERY_PREFIX}/device/{device_id(site_id)}/config"


def entity_naming(platform: str, key: str, site_id: str) -> dict[str, str]:
    """A component's ids, all from its stable key: `unique_id` (HA's registry), `object_id`
    (the entity id HA before 2025.10 gives a new entity: `<platform>.<object_id>`) and
    `default_entity_id` (the same id, as HA 2025.10 on reads it)."""
    object_id = f"{device_id(site_id)}_{key}"
    return {
        "unique_id": object_id,
        "object_id": object_id,
        "default_entity_id": f"{platform}.{object_id}",
    }


def _component(entity: Entity, site_id: str, status_topic: str) -> dict[str, Any]:
    component: dict[str, Any] = {
        "p": entity.platform,
        "name": entity.name,
        **entity_naming(entity.platform, entity.key, site_id),
        "state_topic": status_topic,
        "qos": QOS,
        "value_template": f"{{{{ value_json.{entity.field} }}}}",
        "expire_after": EXPIRE_AFTER_S,
    }
    if entity.resets is not None:  # a total that restarts at each Chicago day or month
        component["last_reset_value_template"] = f"{{{{ value_json.{entity.resets} }}}}"
    extras = {
        "unit_of_measurement": entity.unit,
        "device_class": entity.device_class,
        "state_class": entity.state_class,
        "icon": entity.icon,
    }
    component.update({k: v for k, v in extras.items() if v is not None})
    if entity.options:
        component["options"] = list(entity.options)
    return component


@dataclass(frozen=True)
class ModeTopics:
    """Where the owner's mode select reads (`…/controller/mode`, retained) and writes
    (`…/controller/mode/set`, the one topic the Home Assistant account may publish to)."""

    state: str
    command: str


def mode_select(site_id: str, topics: ModeTopics) -> dict[str, Any]:
    """The owner's mode as an HA select: its option is sent bare and not retained (the
    controller refuses retained requests, which the broker would replay on every reconnect)."""
    return {
        "p": "select",
        "name": "Owner's mode",
        **entity_naming("select", "owner_mode", site_id),
        "state_topic": topics.state,
        "value_template": "{{ value_json.mode }}",
        "command_topic": topics.command,
        "qos": QOS,
        "retain": False,
        "options": list(MODE_NAMES),
        "icon": "mdi:account-cog",
    }


def discovery_config(
    site_id: str,
    status_topic: str,
    availability_topic: str,
    mode: ModeTopics,
    home: bool = False,
) -> dict[str, Any]:
    """The device's discovery payload (HA's device-form schema); `home`: the served profile
    is behind the meter, so the home's power and the bill's savings are entities too."""
    entities = ENTITIES + (HOME_ENTITIES if home else ())
    components = {e.key: _component(e, site_id, status_topic) for e in entities}
    components["owner_mode"] = mode_select(site_id, mode)
    return {
        "dev": {
            "ids": [device_id(site_id)],
            "name": f"rtp-battery {site_id}",
            "mf": "rtp-battery",
            "mdl": "ComEd Hourly Pricing battery controller",
            "sw": __version__,
        },
        "o": {"name": "rtp-battery", "sw": __version__},
        "avty": [{"t": availability_topic}],
        "cmps": components,
    }


@dataclass(frozen=True)
class Announcement:
    """The controller's device config for Home Assistant: published retained (QoS 1) on every
    connect, and again whenever HA's birth topic says `online` (HA restarted and asks)."""

    topic: str
    payload: str
    birth_topic: str = BIRTH_TOPIC

    def publishes(self) -> list[tuple[str, str]]:
        """What to publish, retained, as (topic, payload) pairs."""
        return [(self.topic, self.payload)]

    def asks_again(self, birth_payload: bytes) -> bool:
        """Whether a message on the birth topic asks for the config again."""
        return birth_payload == b"online"


def announcement(
    site_id: str,
    status_topic: str,
    availability_topic: str,
    mode: ModeTopics,
    home: bool = False,
) -> Announcement:
    """The device's announcement (its config topic and discovery payload)."""
    config = discovery_config(site_id, status_topic, availability_topic, mode, home)
    return Announcement(config_topic(site_id), json.dumps(config))
