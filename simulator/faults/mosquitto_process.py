"""A throwaway mosquitto on a loopback port, for tests and benchmarks (never the demo).

mosquitto 2.0: a `listener` line binds all interfaces unless an address is given and turns
anonymous access off; we give both explicitly. Started as root it drops to the `mosquitto`
user, so its files are made world-readable.
"""

from __future__ import annotations

import os
import socket
import stat
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from simulator.world.embedded_broker import free_port

__all__ = ["MosquittoBroker", "denied_publishes", "require_traversable"]


@dataclass
class MosquittoBroker:
    """A mosquitto process with a temp config."""

    host: str
    port: int
    config: Path
    process: subprocess.Popen[bytes] | None = None
    log: Path | None = None

    @classmethod
    def start_in(
        cls,
        directory: Path,
        extra_config: str = "",
        anonymous: bool = True,
        persistence: bool = False,
    ) -> MosquittoBroker:
        """Write a config under `directory` and start the broker on a free port.

        With `persistence`, retained messages survive a (clean) restart, as in production.
        """
        directory.mkdir(parents=True, exist_ok=True)
        directory.chmod(0o777 if persistence else 0o755)  # mosquitto drops to its own user
        port = free_port()
        config = directory / "mosquitto.conf"
        store = (
            f"persistence true\npersistence_location {directory}/\n"
            if persistence
            else "persistence false\n"
        )
        config.write_text(
            f"listener {port} 127.0.0.1\nallow_anonymous {str(anonymous).lower()}\n"
            f"{store}log_dest stdout\nset_tcp_nodelay true\n{extra_config}"
        )
        config.chmod(0o644)
        broker = cls("127.0.0.1", port, config, log=directory / "mosquitto.log")
        broker.start()
        return broker

    def start(self, timeout_s: float = 10.0) -> None:
        """Start (or restart) the process and wait until it accepts connections."""
        log = (self.log or self.config.with_suffix(".log")).open("ab")
        self.process = subprocess.Popen(
            ["mosquitto", "-c", str(self.config)], stdout=log, stderr=subprocess.STDOUT
        )
        deadline = time.monotonic() + timeout_s
        while not self._accepting():
            if self.process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"mosquitto did not start on port {self.port}; see {log.name}")
            time.sleep(0.02)

    def _accepting(self) -> bool:
        try:
            with socket.create_connection((self.host, self.port), timeout=0.2):
                return True
        except OSError:
            return False

    def stop(self) -> None:
        """Terminate and wait."""
        if self.process is not None:
            self.process.terminate()
            self.process.wait(10)
            self.process = None


def require_traversable(work: Path) -> None:
    """Fail with a clear message, not a broker that died reading its files as `mosquitto`
    (as root, mosquitto drops to its own user: every directory above `work` must let it in)."""
    if os.geteuid() != 0:
        return  # mosquitto keeps our uid and can read what we can
    for directory in (work, *work.resolve().parents):
        if not directory.stat().st_mode & stat.S_IXOTH:
            raise ValueError(
                f"{directory} is not traversable by the mosquitto user (mode "
                f"{stat.S_IMODE(directory.stat().st_mode):o}): give it a directory "
                "under a 0755 path, e.g. tempfile.mkdtemp()"
            )


def denied_publishes(broker: MosquittoBroker) -> int:
    """How many publishes the broker logged as denied (its own evidence of the ACL at work)."""
    if broker.log is None or not broker.log.is_file():
        return 0
    text = broker.log.read_text(encoding="utf-8", errors="replace")
    return sum("Denied PUBLISH" in line for line in text.splitlines())
