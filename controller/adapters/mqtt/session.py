"""The controller's MQTT session (paho-mqtt 2.x, VERSION2 callbacks): one connection, each
subscribed topic handed to its handler, announcements on every connect. What a message means
is its handler's business — the battery link (battery_link.py), Home Assistant's discovery,
the owner's mode, the replay's clock (docs/ARCHITECTURE.md) — not the session's.

- `connect_async` + `loop_start`: the first connection is retried too; reconnects back off
  1 s → 60 s without operator action.
- last will `offline` and retained `online` on `…/controller/availability`; `offline` is
  published by hand before a clean disconnect (the will is not sent then);
- the topics are subscribed in `on_connect`, so the subscriptions survive reconnects; the
  announcements (`on_connect`) are published on every connect, each behind its own boundary;
- handlers run in paho's thread and must not block;
- every callback is a boundary: an exception escaping a paho callback ends paho's network
  thread, and the daemon would go deaf while still looking connected. Whatever one message
  raises is caught, counted (`on_message_dropped`, labelled by the topic's fixed role),
  logged once per kind, and the message dropped.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import paho.mqtt.client as mqtt

from controller.wire.mqtt_settings import MqttSettings
from controller.wire.topics import Topics, loop_alive, make_client

__all__ = ["Handler", "MqttSession"]

log = logging.getLogger(__name__)

Handler = Callable[[bytes, bool], None]
"""A subscribed topic's handler: (payload, retained), called in paho's thread."""

OTHER_ROLE = "other"
"""The metric label of a message on no subscribed topic (or one whose topic is not UTF-8)."""


def _topic_of(message: mqtt.MQTTMessage) -> str:
    """The topic, or "" when it is not UTF-8 (paho's `topic` raises then)."""
    try:
        return str(message.topic)
    except UnicodeDecodeError:
        return ""


class MqttSession:
    """One paho session: `subscribe(topic, handler)`, `publish`, announcements on connect.

    `announce=False` (decide-once) leaves `…/controller/availability` and the last will to the
    daemon, so a one-off run never marks the running controller offline.
    """

    def __init__(
        self,
        settings: MqttSettings,
        topics: Topics,
        client_id: str,
        *,
        announce: bool = True,
        on_connection: Callable[[bool], None] = lambda connected: None,
        on_message_dropped: Callable[[str, str], None] = lambda topic, error: None,
    ) -> None:
        self.settings = settings
        self.topics = topics
        self.announce = announce
        self.connected = threading.Event()
        self._on_connection = on_connection
        self._on_message_dropped = on_message_dropped
        self._stopping = False
        """Set by `stop`: the disconnect that follows is ours, not a failure to report."""
        self._logged_drops: set[tuple[str, str]] = set()
        self._lock = threading.Lock()
        self._handlers: dict[str, tuple[str, Handler]] = {}
        self._announcements: list[tuple[str, Callable[[], object]]] = []
        self.client = make_client(
            settings, client_id, topics.controller_availability if announce else None
        )
        self.client.on_connect = self._guarded("connect", self._on_connect)
        self.client.on_disconnect = self._guarded("disconnect", self._on_disconnect)
        self.client.on_message = self._on_message

    def subscribe(self, topic: str, handler: Handler, *, role: str) -> None:
        """Hand `topic`'s messages (QoS 1) to `handler`. `role` names the topic in the dropped
        messages' metric, whose labels must stay a fixed few (never the topic itself)."""
        with self._lock:
            self._handlers[topic] = (role, handler)
        if self.connected.is_set():  # later than the connect: subscribe now too
            self.client.subscribe(topic, qos=1)

    def on_connect(self, what: str, announce: Callable[[], object]) -> None:
        """Run `announce` on every (re)connect, after the subscriptions, behind its own
        boundary (`what` names it in the dropped messages' metric as `connect_<what>`)."""
        with self._lock:
            self._announcements.append((what, announce))

    def publish(
        self,
        topic: str,
        payload: str | bytes,
        *,
        retain: bool = True,
        qos: int = 1,
        queued: bool = False,
    ) -> bool:
        """True when paho sent it on a connected session. With `queued`, also when paho keeps
        it to send after reconnecting: False then only when its bounded queue refused it."""
        info = self.client.publish(topic, payload, qos=qos, retain=retain)
        if queued:
            return info.rc != mqtt.MQTT_ERR_QUEUE_SIZE  # NO_CONN: queued, sent on reconnect
        return info.rc == mqtt.MQTT_ERR_SUCCESS and self.connected.is_set()

    def start(self) -> None:
        """Connect in the background (retries until the broker is there)."""
        self.client.connect_async(
            self.settings.host, self.settings.port, keepalive=self.settings.keepalive_s
        )
        self.client.loop_start()

    def _on_connect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        if reason_code.is_failure:
            log.error(
                "MQTT broker refused the connection: %s (check username/password/TLS)", reason_code
            )
            return
        if self.announce:
            client.publish(self.topics.controller_availability, "online", qos=1, retain=True)
        with self._lock:
            topics, announcements = list(self._handlers), list(self._announcements)
        for topic in topics:
            client.subscribe(topic, qos=1)
        self.connected.set()  # before the announcements: one of them failing must not
        self._on_connection(True)  # leave a link that says `online` and refuses commands
        log.info("MQTT connected to %s:%s", self.settings.host, self.settings.port)
        for what, announce in announcements:
            self._announce(what, announce)

    def _announce(self, what: str, publish: Callable[[], object]) -> None:
        """One optional publish on connect, behind its own boundary."""
        try:
            publish()
        except Exception as error:
            self._dropped(f"connect_{what}", error)

    def _on_disconnect(
        self, client: mqtt.Client, userdata: Any, flags: Any, reason_code: Any, properties: Any
    ) -> None:
        self.connected.clear()
        self._on_connection(False)
        if reason_code.is_failure and not self._stopping:  # our own disconnect is no failure
            log.warning("MQTT disconnected (%s); paho reconnects with backoff", reason_code)

    def _guarded(self, role: str, callback: Callable[..., None]) -> Callable[..., None]:
        """`callback` behind the boundary (see the module's docstring)."""

        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as error:
                self._dropped(role, error)

        return guarded

    def _dropped(self, role: str, error: Exception) -> None:
        """Count a callback that raised, and log it once per (topic role, error type)."""
        kind = (role, type(error).__name__)
        self._on_message_dropped(*kind)
        if kind not in self._logged_drops:
            self._logged_drops.add(kind)
            log.error(
                "MQTT %s handler raised %s; dropped (repeats of this kind are only counted)",
                role,
                kind[1],
                exc_info=error,
            )

    def _role(self, topic: str) -> str:
        """A message's topic as one of a fixed set of names (metric labels must stay few)."""
        entry = self._handlers.get(topic)
        return OTHER_ROLE if entry is None else entry[0]

    def _on_message(self, client: mqtt.Client, userdata: Any, message: mqtt.MQTTMessage) -> None:
        """paho's message callback: the boundary round one message's handling."""
        try:
            self._dispatch(message)
        except Exception as error:
            self._dropped(self._role(_topic_of(message)), error)

    def _dispatch(self, message: mqtt.MQTTMessage) -> None:
        entry = self._handlers.get(message.topic)  # a topic not UTF-8 raises: dropped
        if entry is not None:
            entry[1](bytes(message.payload), bool(message.retain))

    def loop_alive(self) -> bool:
        """Whether paho's network thread is running."""
        return loop_alive(self.client)

    def stop(self, timeout_s: float = 3.0) -> None:
        """Publish `offline`, wait for it, disconnect, stop the loop.

        When paho's network thread has died (the daemon stops because of it), the network
        loop is run here by hand for the last messages: `offline` must still reach the broker.
        """
        self._stopping = True
        manual = not self.loop_alive()
        if manual:  # whatever killed the thread must not run again: no more messages handled
            self.client.on_message = None
        if self.announce and self.connected.is_set():
            info = self.client.publish(
                self.topics.controller_availability, "offline", qos=1, retain=True
            )
            try:
                if manual:
                    self._pump(info.is_published, timeout_s)
                info.wait_for_publish(timeout=0 if manual else timeout_s)
            except (RuntimeError, ValueError):
                log.warning("could not publish offline before disconnecting")
        self.client.disconnect()
        if manual:
            self._pump(lambda: False, 0.2)
        self.client.loop_stop()

    def _pump(self, done: Callable[[], bool], timeout_s: float) -> None:
        """Run paho's network loop in this thread until `done()` or the timeout."""
        deadline = time.monotonic() + timeout_s
        while not done() and time.monotonic() < deadline:
            try:
                if self.client.loop(timeout=0.05) == mqtt.MQTT_ERR_NO_CONN:
                    return  # no socket: the broker has sent the last will (`offline`)
            except Exception:  # the socket may be gone too: the last will says offline then
                return
