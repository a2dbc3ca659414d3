import socket
from pathlib import Path

import pytest

from controller.adapters.systemd.notify import SystemdNotifier, watchdog_interval_s


def test_without_notify_socket_it_is_a_no_op(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    notifier = SystemdNotifier()
    assert not notifier.enabled and notifier.ready() is False


def test_messages_arrive_as_datagrams(tmp_path: Path) -> None:
    path = tmp_path / "notify.sock"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as server:
        server.bind(str(path))
        notifier = SystemdNotifier(str(path))
        assert notifier.ready("model x") and notifier.watchdog() and notifier.stopping()
        received = [server.recv(4096) for _ in range(3)]
    assert received == [b"READY=1\nSTATUS=model x", b"WATCHDOG=1", b"STOPPING=1"]


def test_a_missing_socket_is_logged_not_raised(tmp_path: Path) -> None:
    assert SystemdNotifier(str(tmp_path / "absent.sock")).ready() is False


def test_watchdog_interval_is_half_the_timeout(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_USEC", "60000000")
    assert watchdog_interval_s() == 30
    monkeypatch.delenv("WATCHDOG_USEC")
    assert watchdog_interval_s() is None
