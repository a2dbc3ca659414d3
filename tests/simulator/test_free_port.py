"""`free_port` never hands one process the same port twice, even when the kernel does."""

from __future__ import annotations

from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import pytest

from simulator.world import embedded_broker
from simulator.world.embedded_broker import free_port


class _RepeatingKernel:
    """Sockets whose bind(0) returns the ports given, in order: the kernel's rare repeat of a
    just-closed port, which a real socket cannot be made to do on demand. Only the module's
    own `socket` name is replaced, so no other thread's sockets are fakes."""

    def __init__(self, ports: list[int]) -> None:
        self._ports: Iterator[int] = iter(ports)

    def __call__(self) -> Any:
        kernel = self

        class _Socket:
            def __enter__(self) -> _Socket:
                return self

            def __exit__(self, *exc: object) -> None:
                return None

            def bind(self, address: tuple[str, int]) -> None:
                self.port = next(kernel._ports)

            def getsockname(self) -> tuple[str, int]:
                return ("127.0.0.1", self.port)

        return _Socket()


def test_a_port_the_kernel_repeats_is_not_handed_out_twice(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(embedded_broker, "_given_ports", set())
    monkeypatch.setattr(
        embedded_broker, "socket", SimpleNamespace(socket=_RepeatingKernel([40001, 40001, 40002]))
    )
    assert [free_port(), free_port()] == [40001, 40002]


def test_it_gives_up_with_an_error_rather_than_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(embedded_broker, "_given_ports", {40001})
    tries = [40001] * embedded_broker.FREE_PORT_TRIES
    monkeypatch.setattr(embedded_broker, "socket", SimpleNamespace(socket=_RepeatingKernel(tries)))
    with pytest.raises(OSError, match="not given already"):
        free_port()


def test_real_ports_are_distinct() -> None:
    ports = [free_port() for _ in range(50)]
    assert len(set(ports)) == len(ports)
    assert all(1024 <= port <= 65535 for port in ports)
