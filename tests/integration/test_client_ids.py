"""No account on the broker can take the controller's MQTT client id (issue 20, item 5).

The real daemon on the system clock and real mosquitto: a client that connects with the id
the controller used to have (`rtp-battery-controller-<site>`, what `mosquitto_sub -i` would
send) no longer knocks it off — its id carries a random suffix kept in the state dir, the
same at every start. On the old daemon each such connect was a disconnect of the controller
(and its `offline` last will).
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion

from controller.stores.client_id import SUFFIX_FILE_NAME, install_client_id
from simulator.world.comed_api import ComedApiServer, load_text_recording
from tests.conftest import (
    Broker,
    Subscriber,
    controller_config,
    free_port,
    metric_lines,
    run_cli,
    wait_until,
)

AVAILABILITY = "rtp-battery/ids/controller/availability"


@pytest.fixture
def comed(comed_raw_2024: Path) -> Iterator[ComedApiServer]:
    with ComedApiServer(load_text_recording(comed_raw_2024)) as server:
        yield server


def _config(tmp_path: Path, broker: Broker, comed: ComedApiServer, bundle: Path, port: int) -> Path:
    return controller_config(
        tmp_path / "controller.toml",
        site_id="ids",
        state_dir=tmp_path / "state",
        broker=broker,
        base_url=comed.base_url,
        model_dir=bundle,
        metrics_port=port,
        comed={"backoff_s": 0, "max_attempts": 1},
    )


def _connect_as(broker: Broker, client_id: str) -> None:
    """Connect with `client_id`, as an impostor would, and leave again."""
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=client_id)
    client.connect(broker.host, broker.port)
    client.loop_start()
    wait_until(client.is_connected, 5, "the impostor connected")
    client.disconnect()
    client.loop_stop()


def test_a_client_with_the_readable_id_does_not_knock_the_controller_off(
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    comed: ComedApiServer,
    smoke_bundle: Path,
) -> None:
    metrics_port = free_port()
    config = _config(tmp_path, mosquitto, comed, smoke_bundle, metrics_port)
    proc = run_cli("controller", "run", "--config", str(config))
    try:
        wait_until(lambda: subscriber.last(AVAILABILITY) == b"online", 30, "controller online")
        for _ in range(5):
            _connect_as(mosquitto, "rtp-battery-controller-ids")
        _connect_as(mosquitto, "rtp-battery-controller-ids-once")
        (connected,) = metric_lines(metrics_port, "rtp_battery_mqtt_connected ")
        assert connected.endswith(" 1.0")
        assert subscriber.count(AVAILABILITY) == 1  # one `online`, no `offline` will between
    finally:
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "MQTT disconnected" not in err
    suffix = (tmp_path / "state" / SUFFIX_FILE_NAME).read_text().strip()
    assert len(suffix) == 12  # 48 random bits
    # the same id at the next start: the broker sees one stable client per install
    assert install_client_id("x", tmp_path / "state") == f"x-{suffix}"


def test_each_install_gets_its_own_suffix_and_a_read_only_one_still_gets_a_random_id(
    tmp_path: Path,
) -> None:
    first = install_client_id("rtp-battery-controller-home", tmp_path / "a")
    second = install_client_id("rtp-battery-controller-home", tmp_path / "b")
    assert first != second and first.startswith("rtp-battery-controller-home-")
    (tmp_path / "a" / SUFFIX_FILE_NAME).write_text("not ours\n")  # a damaged file: drawn anew
    assert install_client_id("c", tmp_path / "a") != "c-not ours"
    blocker = tmp_path / "file"
    blocker.write_text("")
    unsaved = install_client_id("c", blocker / "state")  # cannot be kept: still unguessable
    assert len(unsaved) == len("c-") + 12


class _KilledThread(BaseException):
    """What no message can raise any more (the callbacks catch every Exception): the one way
    left to end paho's network thread, injected because no real input can do it."""


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")  # the kill
def test_a_dead_mqtt_thread_stops_the_daemon_non_zero_and_leaves_it_offline(
    tmp_path: Path,
    mosquitto: Broker,
    subscriber: Subscriber,
    comed: ComedApiServer,
    smoke_bundle: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """If paho's thread dies anyway, the daemon must not go on looking `online` while deaf:
    it stops with EXIT_PART_DIED (systemd's Restart=on-failure restarts it) and availability
    reads `offline`. On the old daemon it withheld the watchdog ping and ran on, `online`."""
    import threading

    from controller import daemon
    from controller.adapters.mqtt.session import MqttSession
    from controller.settings import load_settings

    config = _config(tmp_path, mosquitto, comed, smoke_bundle, free_port())
    config.write_text(config.read_text() + "[schedule]\nstartup_wait_s = 1\n")  # no battery
    settings = load_settings(config)
    monkeypatch.setenv("WATCHDOG_USEC", "400000")  # the liveness check every 0.2 s
    stop = threading.Event()
    exit_codes: list[int] = []
    runner = threading.Thread(target=lambda: exit_codes.append(daemon.run(settings, stop)))
    runner.start()
    try:
        wait_until(lambda: subscriber.last(AVAILABILITY) == b"online", 30, "controller online")
        wait_until((tmp_path / "state" / "ledger.sqlite3").exists, 30, "ticking")

        def die(self: MqttSession, message: object) -> None:
            raise _KilledThread

        monkeypatch.setattr(MqttSession, "_dispatch", die)
        subscriber.publish("rtp-battery/ids/battery/state", b"{}", retain=False)
        runner.join(30)
        assert exit_codes == [daemon.EXIT_PART_DIED]
        wait_until(lambda: subscriber.last(AVAILABILITY) == b"offline", 10, "offline")
    finally:
        stop.set()
        runner.join(30)
