"""An embedded MQTT broker (amqtt) for the zero-setup demo only.

Bound to 127.0.0.1 on a given port, anonymous, in its own thread and event loop. amqtt speaks
MQTT 3.1.1 only (our clients use 3.1.1) and has a known bug losing QoS 1/2 in-flight messages
across reconnects of persistent sessions (docs/ARCHITECTURE.md): use mosquitto for anything real.

`free_port` is where the demo, the tests and the fault harness get their loopback ports:
outside the kernel's ephemeral range, so no outgoing connection takes one first.
"""

from __future__ import annotations

import asyncio
import logging
import random
import socket
import threading
from pathlib import Path
from typing import Any

__all__ = ["FREE_PORT_TRIES", "EmbeddedBroker", "ephemeral_range", "free_port", "port_band"]

EPHEMERAL_RANGE_FILE = Path("/proc/sys/net/ipv4/ip_local_port_range")
LINUX_DEFAULT_EPHEMERAL = (32768, 60999)
"""The kernel's default when the file cannot be read (not Linux, no /proc)."""
LOWEST_PORT = 20000
"""Ports below this are where services commonly listen (1883, 5432, 8080, 9090, 9464 …)."""
MIN_BAND_PORTS = 1000
FREE_PORT_TRIES = 100
_given_ports: set[int] = set()
_given_ports_lock = threading.Lock()
_random = random.Random()
"""A random pick, not a walk from one end: parallel test processes seldom choose alike."""


def ephemeral_range(path: Path = EPHEMERAL_RANGE_FILE) -> tuple[int, int]:
    """The kernel's ephemeral port range [low, high]: where outgoing connections get their
    local port, and where bind(0) picks one."""
    try:
        low, high = (int(field) for field in path.read_text().split())
    except (OSError, ValueError):
        return LINUX_DEFAULT_EPHEMERAL
    return low, high


def port_band(ephemeral: tuple[int, int]) -> range:
    """The ports `free_port` hands out: outside the ephemeral range, preferably below it.

    A port from the ephemeral range can be taken between being handed out and being listened
    on by any process's outgoing connection (a respawned controller once exited "already in
    use" on a metrics port a client connection held); outside it only explicit binds compete.
    """
    low, high = ephemeral
    bands = (range(LOWEST_PORT, low), range(max(high + 1, LOWEST_PORT), 65536), range(1024, low))
    for band in bands:
        if len(band) >= MIN_BAND_PORTS:
            return band
    raise OSError(
        f"the ephemeral port range {low}-{high} ({EPHEMERAL_RANGE_FILE}) leaves fewer than "
        f"{MIN_BAND_PORTS} ports outside it; narrow it to give tests their own ports"
    )


def _binds(host: str, port: int) -> bool:
    """True when nothing holds `port` on `host` right now."""
    with socket.socket() as sock:
        try:
            sock.bind((host, port))
        except OSError:
            return False
    return True


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port outside the kernel's ephemeral range that is free right now on `host` and
    that this process has not been given before.

    Callers take several ports before anything listens on them (a broker's, a ComEd stand-in's,
    a metrics port). Outside the ephemeral range no outgoing connection can take one in the
    meantime (see `port_band`), and remembering what was handed out keeps one process's ports
    distinct (a controller's metrics port equal to its replay's API port stops one of them).
    """
    band = port_band(ephemeral_range())
    with _given_ports_lock:
        for _ in range(FREE_PORT_TRIES):
            port = _random.choice(band)
            if port not in _given_ports and _binds(host, port):
                _given_ports.add(port)
                return port
    raise OSError(
        f"no free port in {band.start}-{band.stop - 1} on {host} that this process was not "
        "given already"
    )


class EmbeddedBroker:
    """amqtt in a background thread."""

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        import amqtt  # noqa: F401  (the [sim] extra; fail before an event loop exists)

        self.host, self.port = host, port
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, daemon=True, name="amqtt")
        self._broker: Any = None

    def start(self, timeout_s: float = 10.0) -> EmbeddedBroker:
        """Start listening (raises if the port cannot be bound)."""
        from amqtt.broker import Broker

        for name in ("amqtt", "transitions"):
            logging.getLogger(name).setLevel(logging.WARNING)
        config = {
            "listeners": {"default": {"type": "tcp", "bind": f"{self.host}:{self.port}"}},
            "plugins": {
                "amqtt.plugins.authentication.AnonymousAuthPlugin": {"allow_anonymous": True}
            },
        }
        self._thread.start()

        async def create_and_start() -> Any:
            broker = Broker(config)
            await broker.start()
            return broker

        self._broker = asyncio.run_coroutine_threadsafe(create_and_start(), self._loop).result(
            timeout_s
        )
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        """Shut down and stop the thread."""
        if self._broker is not None:
            asyncio.run_coroutine_threadsafe(self._broker.shutdown(), self._loop).result(timeout_s)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout_s)
