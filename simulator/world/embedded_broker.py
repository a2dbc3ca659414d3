"""An embedded MQTT broker (amqtt) for the zero-setup demo only.

Bound to 127.0.0.1 on a given port, anonymous, in its own thread and event loop. amqtt speaks
MQTT 3.1.1 only (our clients use 3.1.1) and has a known bug losing QoS 1/2 in-flight messages
across reconnects of persistent sessions (docs/ARCHITECTURE.md): use mosquitto for anything real.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import threading
from typing import Any

_given_ports: set[int] = set()
_given_ports_lock = threading.Lock()
FREE_PORT_TRIES = 100


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now on `host` and that this process has not been given
    before.

    Callers take several ports before anything listens on them (a broker's, a ComEd stand-in's,
    a metrics port), and the kernel may hand the same closed port to two binds in a row (2 in
    10,000 triples here): a controller's metrics port equal to its replay's API port leaves one
    of the two unable to start. Remembering what was handed out makes one process's ports
    distinct.
    """
    with _given_ports_lock:
        for _ in range(FREE_PORT_TRIES):
            with socket.socket() as sock:
                sock.bind((host, 0))
                port = int(sock.getsockname()[1])
            if port not in _given_ports:
                _given_ports.add(port)
                return port
    raise OSError(f"no free port on {host} that this process was not given already")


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
