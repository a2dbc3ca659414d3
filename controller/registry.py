"""Which adapter serves which port, chosen by a setting (`price_source`, `battery_link`).

A new price source or battery link is one new module under `controller/adapters/` and one
entry here (plus its `Literal` value in settings.py); the daemon asks this registry, never a
concrete class. Today: ComEd for prices, MQTT for the battery (docs/ARCHITECTURE.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from controller.adapters.comed.archive import ComedArchive
from controller.adapters.comed.client import ComedClient
from controller.adapters.homeassistant.discovery import Announcement, ModeTopics, announcement
from controller.adapters.mqtt.battery_link import MqttBatteryLink
from controller.adapters.mqtt.session import MqttSession
from controller.adapters.prometheus.metrics import ControllerMetrics
from controller.app import replay_clock
from controller.app.ports import BatteryLink, MarketPrices, Policy, PriceArchive
from controller.core.prints import IntervalStamp, PricePoint
from controller.core.profiles import Profile
from controller.errors import ModelBundleError
from controller.model.loader import Sb3DqnPolicy
from controller.settings import ControllerSettings
from controller.stores.prices import PriceStore
from controller.wire.messages import BatteryState, SimClock
from controller.wire.topics import Topics

__all__ = [
    "PRICE_ARCHIVES",
    "PRICE_SOURCES",
    "PRINT_RULES",
    "LinkHooks",
    "PrintRules",
    "announce_discovery",
    "controller_metrics",
    "home_assistant_discovery",
    "load_policy",
    "mqtt_session",
    "plan_hint",
    "price_archive",
    "price_store",
    "print_rules",
    "serves_home",
]


def comed(
    settings: ControllerSettings,
    on_implausible: Callable[[list[PricePoint]], None],
) -> MarketPrices:
    """ComEd Hourly Pricing: one client (one keep-alive session) for both feeds."""
    c = settings.comed
    return ComedClient(
        on_implausible=on_implausible,
        base_url=c.base_url,
        day_ahead_url=c.resolved_day_ahead_url(),
        connect_timeout_s=c.connect_timeout_s,
        read_timeout_s=c.read_timeout_s,
        max_attempts=c.max_attempts,
        backoff_s=c.backoff_s,
    )


@dataclass
class LinkHooks:
    """What the daemon wants told about the battery link (metrics, the state check)."""

    on_state_rejected: Callable[[], None] = lambda: None
    on_message_dropped: Callable[[str, str], None] = lambda topic, error: None
    on_connection: Callable[[bool], None] = lambda connected: None
    on_state: Callable[[BatteryState], None] = lambda state: None
    state_check: Callable[[BatteryState], str | None] = lambda state: None
    on_sim_clock: Callable[[SimClock], None] | None = None
    announce: bool = True
    client_id: str = ""
    """The link's client id (empty: `mqtt.client_id`, else the site's readable default); the
    daemon passes the install's unguessable one (stores/client_id.py)."""
    client_suffix: str = ""
    discovery: bool = False
    """Announce the controller to Home Assistant (`[homeassistant] discovery`)."""


def mqtt_session(settings: ControllerSettings, hooks: LinkHooks) -> tuple[MqttSession, BatteryLink]:
    """The controller's MQTT session and the battery link on it (its state topic subscribed
    first), then Home Assistant's discovery and the replay's clock when the hooks ask; the
    owner's mode binds later (controller/app/owner_view.py)."""
    client_id = (
        settings.mqtt.client_id or hooks.client_id or f"rtp-battery-controller-{settings.site_id}"
    )
    topics = Topics(settings.topic_prefix)
    session = MqttSession(
        settings.mqtt,
        topics,
        client_id + hooks.client_suffix,
        announce=hooks.announce,
        on_connection=hooks.on_connection,
        on_message_dropped=hooks.on_message_dropped,
    )
    link = BATTERY_LINKS[settings.battery_link](settings, session, hooks)
    if hooks.discovery:
        home = serves_home(settings)
        announce_discovery(session, home_assistant_discovery(settings.site_id, topics, home))
    if hooks.on_sim_clock is not None:
        replay_clock.listen(session, hooks.on_sim_clock)
    return session, link


def mqtt(settings: ControllerSettings, session: MqttSession, hooks: LinkHooks) -> MqttBatteryLink:
    """The MQTT battery link on the session (commands out, battery state in)."""
    return MqttBatteryLink(
        session,
        on_state_rejected=hooks.on_state_rejected,
        state_check=hooks.state_check,
        on_state=hooks.on_state,
    )


def serves_home(settings: ControllerSettings) -> bool:
    """The served bundle's profile is behind the meter (docs/HOME.md)."""
    from controller.core.profiles import get_profile

    return get_profile(settings.policy.resolved_profile()).home is not None


def home_assistant_discovery(site_id: str, topics: Topics, home: bool = False) -> Announcement:
    """The controller as one Home Assistant device (adapters/homeassistant/discovery.py);
    `home`: it serves a profile behind the meter (the home's power and savings too)."""
    mode = ModeTopics(topics.mode, topics.mode_set)
    return announcement(site_id, topics.status, topics.controller_availability, mode, home)


def announce_discovery(session: MqttSession, discovery: Announcement) -> None:
    """Home Assistant's config on every connect, and again when HA's birth topic says
    `online` (retained, QoS 1)."""

    def publish() -> None:
        for topic, payload in discovery.publishes():
            session.publish(topic, payload)

    def on_birth(payload: bytes, retained: bool) -> None:
        if discovery.asks_again(payload):  # HA (re)started: it asks for the config again
            publish()

    session.subscribe(discovery.birth_topic, on_birth, role="birth")
    session.on_connect("discovery", publish)


PRICE_SOURCES: dict[
    str, Callable[[ControllerSettings, Callable[[list[PricePoint]], None]], MarketPrices]
] = {
    "comed": comed,
}
BATTERY_LINKS: dict[str, Callable[[ControllerSettings, MqttSession, LinkHooks], BatteryLink]] = {
    "mqtt": mqtt,
}


def comed_archive(
    base_url: str, interval_stamp: IntervalStamp, read_timeout_s: float, day_ahead_url: str | None
) -> PriceArchive:
    """ComEd's history as files (adapters/comed/archive.py)."""
    return ComedArchive(base_url, interval_stamp, read_timeout_s, day_ahead_url)


PRICE_ARCHIVES: dict[str, Callable[[str, IntervalStamp, float, str | None], PriceArchive]] = {
    "comed": comed_archive,
}
"""By `price_source`: a source's history for `prices fetch` (its own options) and `retrain`
(`price_archive`, the settings')."""


def price_archive(settings: ControllerSettings) -> PriceArchive:
    """The configured price source's history, downloaded as its settings say (`retrain`)."""
    c = settings.comed
    return PRICE_ARCHIVES[settings.price_source](
        c.base_url, c.interval_stamp, c.read_timeout_s, c.resolved_day_ahead_url()
    )


@dataclass(frozen=True)
class PrintRules:
    """What the daemon needs to know of a price source besides its port: which end of its
    interval it stamps a print with and how many of an hour's prints make the hour just ended
    complete (the price store's two rules), and how long one tick's requests may take."""

    interval_stamp: IntervalStamp
    min_prints_per_hour: int
    tick_deadline_s: float


def _comed_rules(settings: ControllerSettings) -> PrintRules:
    c = settings.comed
    return PrintRules(c.interval_stamp, c.min_prints_per_hour, c.tick_deadline_s)


PRINT_RULES: dict[str, Callable[[ControllerSettings], PrintRules]] = {"comed": _comed_rules}
"""By `price_source`: the source's `PrintRules`, from its own settings section."""


def print_rules(settings: ControllerSettings) -> PrintRules:
    """The configured price source's `PrintRules`."""
    return PRINT_RULES[settings.price_source](settings)


def price_store(settings: ControllerSettings, path: Path | None = None) -> PriceStore:
    """The price cache under the state dir, on the configured source's print rules."""
    rules = print_rules(settings)
    path = path or settings.state_dir / "prices.sqlite3"
    return PriceStore(path, rules.interval_stamp, rules.min_prints_per_hour)


@dataclass(frozen=True)
class LoadedPolicy:
    """A verified bundle's policy on the `Policy` port, with what the metrics show of it."""

    policy: Policy
    model_id: str
    observation_version: str
    plan_hint: str
    """Who plans the observation's hint: "nowcast_mpc", "sdp_mpc", "day_ahead", … or "none"."""


def load_policy(bundle_dir: Path, profile: Profile) -> LoadedPolicy:
    """Verify and load a bundle for `profile` (controller/model/loader.py); a bad bundle is a
    ModelBundleError, and the daemon keeps what it had."""
    policy = Sb3DqnPolicy.load(bundle_dir, profile)
    if policy.manifest is None:  # load always reads one; a hand-made policy has none
        raise ModelBundleError(f"{bundle_dir}: loaded without a manifest")
    return LoadedPolicy(
        policy, policy.model_id, policy.manifest.observation.version, plan_hint(profile)
    )


def plan_hint(profile: Profile) -> str:
    """The planner behind a profile's plan hint, as the model-info metric names it."""
    spec = profile.slot_observation
    if spec is None:
        return profile.observation.hint
    planners = {
        "nowcast": "nowcast_mpc",
        "sdp": "sdp_mpc",
        "home_nowcast": "home_nowcast_mpc",
        "home_sdp": "home_sdp_mpc",
    }
    return planners.get(spec.hint_planner, "none")


def controller_metrics(clock: Callable[[], float], *, day_ahead: bool) -> ControllerMetrics:
    """The controller's exporter: the `Metrics` port the loop reports to, and what the daemon
    adds around it (the model, the link, the scheduler, /metrics itself)."""
    return ControllerMetrics(clock, day_ahead=day_ahead)
