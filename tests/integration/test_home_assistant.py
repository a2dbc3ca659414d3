"""Home Assistant MQTT discovery on a real mosquitto: the device config arrives retained,
appears again after Home Assistant's birth message, is removed by `controller discovery
--remove`, and each entity's template reads a value from a real tick's status."""

from __future__ import annotations

import json
import re
from datetime import UTC, datetime
from pathlib import Path

import jinja2
import pytest

from controller.adapters.homeassistant.discovery import BIRTH_TOPIC, ENTITIES, config_topic
from controller.adapters.mqtt.session import MqttSession
from controller.app.owner_override import OwnerOverride
from controller.app.status import StatusSources, controller_status
from controller.core.profiles import get_profile
from controller.core.slots import DEFAULT_TIMING
from controller.model.loader import Sb3DqnPolicy
from controller.registry import announce_discovery, home_assistant_discovery
from controller.stores.owner_mode import OwnerModeFile
from controller.wire.messages import parse_mode_request
from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics
from simulator.shared_data import REPO_ROOT
from tests.conftest import Broker, Subscriber, run_cli, wait_until
from tests.intra_hour_market import spiky_market
from tests.slot_stack import battery_state, loop_on_stand_in

TOPICS = Topics("rtp-battery/home")


def test_the_discovery_config_follows_home_assistants_device_schema() -> None:
    config = json.loads(home_assistant_discovery("home", TOPICS).payload)
    assert config["dev"]["ids"] == ["rtp_battery_home"] and config["o"]["name"] == "rtp-battery"
    assert config["avty"] == [{"t": TOPICS.controller_availability}]
    components = dict(config["cmps"])
    select = components.pop("owner_mode")  # the owner's mode: reads its topic, writes the set
    assert select["p"] == "select" and select["options"] == ["auto", "idle", "charge", "discharge"]
    assert (select["state_topic"], select["command_topic"]) == (TOPICS.mode, TOPICS.mode_set)
    assert select["retain"] is False  # the controller refuses retained requests
    assert len({c["unique_id"] for c in components.values()}) == len(components) == len(ENTITIES)
    for component in components.values():
        assert component["p"] == "sensor" and component["state_topic"] == TOPICS.status
        assert component["unique_id"].startswith("rtp_battery_home_")
    prices = [c for c in components.values() if "price" in c["unique_id"]]
    assert {c["unit_of_measurement"] for c in prices} == {"USD/kWh"}  # HA's Energy dashboard
    assert {c["name"] for c in prices} >= {
        "ComEd price, last complete hour",
        "ComEd price, this hour so far",
    }
    money = [c for c in components.values() if c.get("device_class") == "monetary"]
    assert {c["unit_of_measurement"] for c in money} == {"USD"} and len(money) == 2


def _ha_slug(text: str) -> str:
    """Home Assistant's `util.slugify` (python-slugify with `_`) for ASCII text: lower case, each
    run of anything but a-z and 0-9 one `_`, none at the ends ("Owner's mode" → owner_s_mode)."""
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def test_each_component_sets_its_qos_and_no_two_entities_get_the_same_id() -> None:
    """HA 2025.4 took no device-level `qos` for the components (it subscribed and sent the mode
    at QoS 0), and named a second entity whose name slugified like the first `…_2`: "Battery
    charge" and "Battery charge (%)" were `sensor.rtp_battery_home_battery_charge` and `…_2`."""
    config = json.loads(home_assistant_discovery("home", TOPICS).payload)
    assert "qos" not in config, "qos belongs on each component"
    components = config["cmps"]
    for key, component in components.items():
        if {"state_topic", "command_topic"} & component.keys():
            assert component.get("qos") == 1, key
    device = _ha_slug(config["dev"]["name"])
    from_names = [f"{device}_{_ha_slug(c['name'])}" for c in components.values()]
    assert len(set(from_names)) == len(from_names), sorted(from_names)
    ids = [c.get("default_entity_id") for c in components.values()]
    assert len(set(ids)) == len(ids) == len(components)
    for key, component in components.items():
        object_id = component.get("object_id")  # what HA 2025.4 makes the entity id from
        assert object_id == _ha_slug(object_id or "") == f"rtp_battery_home_{key}", key
        assert component["default_entity_id"] == f"{component['p']}.{object_id}"  # HA 2025.10+


def test_the_config_is_retained_and_published_again_when_home_assistant_comes_online(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    session = MqttSession(
        MqttSettings(host=mosquitto.host, port=mosquitto.port), TOPICS, "controller-ha-test"
    )
    announce_discovery(session, home_assistant_discovery("home", TOPICS))
    session.start()
    topic = config_topic("home")
    try:
        wait_until(lambda: subscriber.count(topic) == 1, 5, "the config on connect")
        late = _retained(mosquitto, topic)  # a Home Assistant that starts later still gets it
        assert late is not None and json.loads(late)["dev"]["ids"] == ["rtp_battery_home"]
        subscriber.publish(BIRTH_TOPIC, "offline", retain=False)
        subscriber.publish(BIRTH_TOPIC, "online", retain=False)
        wait_until(lambda: subscriber.count(topic) == 2, 5, "the config after HA's birth")
    finally:
        session.client.disconnect()
        session.client.loop_stop()
    config = tmp_path / "controller.toml"
    config.write_text(
        f'site_id = "home"\nstate_dir = "{tmp_path / "state"}"\n'
        f'[mqtt]\nhost = "{mosquitto.host}"\nport = {mosquitto.port}\n'
    )
    proc = run_cli("controller", "discovery", "--config", str(config), "--remove")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert f"removed {topic}" in out
    assert _retained(mosquitto, topic) is None  # the empty retained payload deleted it


def _retained(broker: Broker, topic: str) -> bytes | None:
    """What a fresh subscriber gets retained on `topic` (None: nothing within 0.5 s of its
    SUBACK, when the broker sends retained messages)."""
    import threading
    import time

    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion

    got: list[bytes] = []
    subscribed = threading.Event()
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="ha-late")
    client.on_connect = lambda c, *_: c.subscribe(topic, qos=1)
    client.on_subscribe = lambda *_: subscribed.set()
    client.on_message = lambda c, u, m: got.append(bytes(m.payload)) if m.retain else None
    client.connect(broker.host, broker.port)
    client.loop_start()
    try:
        wait_until(subscribed.is_set, 5, "subscribed")
        deadline = time.monotonic() + 0.5
        while not got and time.monotonic() < deadline:
            time.sleep(0.01)
        return got[0] if got else None
    finally:
        client.disconnect()
        client.loop_stop()


def test_each_entity_reads_a_value_from_a_real_ticks_status(tmp_path: Path) -> None:
    """A real slot tick (real stores, the ComEd stand-in over HTTP, the bundled da5-fit agent), then
    every discovery template rendered as Home Assistant renders it (Jinja2, `value_json`)."""
    market = spiky_market(hours=110, seed=12)
    profile = get_profile("da5-fit")
    policy = Sb3DqnPolicy.load(REPO_ROOT / "models" / "da5-fit", profile)
    clock = {"t": 0.0}
    loop, source, server = loop_on_stand_in(tmp_path, market, policy, profile, clock)
    try:
        for k in range(15):  # to slot 2 of the hour after: a complete last hour, one print of it
            clock["t"] = float(DEFAULT_TIMING.decision_utc(market.hour_start_utc(100) + 300 * k))
            now = datetime.fromtimestamp(clock["t"], UTC)
            source.state = battery_state(6.75, now)
            result = loop.tick(now)
        sources = StatusSources(
            loop.store,
            None if loop.day_ahead is None else loop.day_ahead.store,
            loop.ledger,
            loop.owner,
            loop.profile.battery.capacity_kwh,
            loop.limits.max_battery_state_age_s,
        )
        status = controller_status(sources, result.decision, source.state, clock["t"])
        owner = OwnerOverride("home", loop.ledger, OwnerModeFile(tmp_path), 300)
        owner.change(parse_mode_request(b"idle"), clock["t"])
        mode_state = json.loads(owner.state(clock["t"]).to_json())
    finally:
        server.stop()
    config = json.loads(home_assistant_discovery("home", TOPICS).payload)
    env = jinja2.Environment()
    payload = json.loads(json.dumps(status))  # what HA receives: JSON
    for key, component in config["cmps"].items():
        state = mode_state if component["state_topic"] == TOPICS.mode else payload
        value = env.from_string(component["value_template"]).render(value_json=state)
        assert value not in ("", "None"), f"{key}: {component['value_template']} → {value!r}"
        if "unit_of_measurement" in component:
            float(value)  # a numeric sensor must get a number
        if "options" in component:
            assert value in component["options"]
    assert status["price_last_hour_start_utc"] != status["price_hour_start_utc"]
    assert status["price_hour_so_far_prints"] == 1  # one print of the new hour is known
    assert status["charge_percent"] == pytest.approx(50.0)
    stamps = {k: v for k, v in status.items() if k.endswith("_utc") and v is not None}
    assert stamps and all(v.endswith("Z") for v in stamps.values()), stamps  # one style


def test_the_daemon_announces_itself_and_keeps_its_status_current(
    tmp_path: Path, mosquitto: Broker, comed_rt_2024_csv: Path, comed_da_2024_csv: Path
) -> None:
    """`[homeassistant] discovery = true` on the real daemon, through a one-day replay: the
    device config is retained, and the retained status is the last hour's decision."""
    import sqlite3

    from controller.price_files import load_price_file, save_price_file
    from tests.replay_run import replay_through_controller

    series = load_price_file(comed_rt_2024_csv)
    start = load_price_file(comed_da_2024_csv).start_utc - 48 * 3600
    prices = tmp_path / "prices.csv"
    save_price_file(prices, series.slice_utc(start, start + (48 + 24) * 3600))
    replay_through_controller(
        tmp_path,
        mosquitto,
        REPO_ROOT / "models" / "da-hourly",
        prices,
        comed_da_2024_csv,
        extra_config="[homeassistant]\ndiscovery = true\n",
    )
    config = _retained(mosquitto, config_topic("e2e"))
    assert config is not None and json.loads(config)["dev"]["ids"] == ["rtp_battery_e2e"]
    status_payload = _retained(mosquitto, Topics("rtp-battery/e2e").status)
    assert status_payload is not None
    status = json.loads(status_payload)
    with sqlite3.connect(tmp_path / "controller" / "ledger.sqlite3") as db:
        decision_id, action = db.execute(
            "SELECT decision_id, action FROM decisions ORDER BY slot_start_utc DESC LIMIT 1"
        ).fetchone()
    assert (status["decision_id"], status["action"]) == (decision_id, action)
    assert status["price_last_hour_usd_per_kwh"] is not None
    assert status["day_ahead_usd_per_kwh"] is not None and status["charge_kwh"] is not None


def test_discovery_print_names_every_topic_it_publishes_and_reads(tmp_path: Path) -> None:
    config = tmp_path / "c.toml"
    config.write_text(f'site_id = "home"\nstate_dir = "{tmp_path}"\n')
    done = run_cli("controller", "discovery", "--config", str(config), "--print")
    out, err = done.communicate(timeout=60)
    assert done.returncode == 0, err
    for topic in (config_topic("home"), TOPICS.status, TOPICS.mode, BIRTH_TOPIC, TOPICS.mode_set):
        assert topic in out, topic
    body = out.split(":\n", 1)[1].split(f"\n{TOPICS.status}", 1)[0]
    assert "owner_mode" in json.loads(body)["cmps"]
