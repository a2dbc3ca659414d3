"""systemd notify protocol: one datagram to `$NOTIFY_SOCKET` per message.

A no-op without `NOTIFY_SOCKET` (not under systemd, or in tests). Abstract sockets (`@name`)
are supported. Errors are logged, never raised: a notify failure must not stop the controller,
and systemd's watchdog will notice a silent one.
"""

from __future__ import annotations

import logging
import os
import socket

__all__ = ["SystemdNotifier", "watchdog_interval_s"]

log = logging.getLogger(__name__)


class SystemdNotifier:
    """READY=1, WATCHDOG=1, RELOADING=1, STOPPING=1, STATUS=…"""

    def __init__(self, socket_path: str | None = None) -> None:
        self.address = socket_path if socket_path is not None else os.environ.get("NOTIFY_SOCKET")
        if self.address and self.address.startswith("@"):
            self.address = "\0" + self.address[1:]

    @property
    def enabled(self) -> bool:
        """Whether there is a socket to talk to."""
        return bool(self.address)

    def notify(self, message: str) -> bool:
        """Send one message; True if sent."""
        if not self.address:
            return False
        try:
            with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
                sock.sendto(message.encode(), self.address)
            return True
        except OSError as error:
            log.warning("systemd notify %r failed: %s", message, error)
            return False

    def ready(self, status: str = "") -> bool:
        """Start-up finished."""
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self) -> bool:
        """Still alive (only call after checking the loops are)."""
        return self.notify("WATCHDOG=1")

    def reloading(self) -> bool:
        """A SIGHUP reload started (READY=1 follows when it is done)."""
        return self.notify("RELOADING=1")

    def stopping(self) -> bool:
        """Shutting down."""
        return self.notify("STOPPING=1")


def watchdog_interval_s() -> float | None:
    """Half of `$WATCHDOG_USEC` in seconds, as systemd recommends; None when unset."""
    usec = os.environ.get("WATCHDOG_USEC")
    if not usec or not usec.isdigit() or int(usec) == 0:
        return None
    return int(usec) / 2e6
