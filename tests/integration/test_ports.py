"""Ports and time scales at the CLI, as real processes (issue items 9 and 11): a port out of
range or already in use, and a time scale of 0, < 0, NaN, inf or 1e12, each end the process
with exit status 2 and one line on stderr — never a traceback, never a hang that ignores
SIGTERM. Brokers are real mosquitto; "in use" is a real listening socket on 127.0.0.1."""

from __future__ import annotations

import signal
import socket
import subprocess
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from controller.price_files import save_price_file
from controller.wire.topics import Topics
from simulator.world.embedded_broker import free_port
from tests.conftest import Broker, Subscriber, random_series, run_cli, wait_until

EXIT_DEADLINE_S = 10.0
"""Real seconds a refused start may take (interpreter and imports), and SIGTERM's budget."""


@pytest.fixture
def taken_port() -> Iterator[int]:
    """A port some other process is listening on."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield int(sock.getsockname()[1])


@pytest.fixture
def prices_csv(tmp_path: Path) -> Path:
    path = tmp_path / "prices.csv"
    save_price_file(path, random_series(48 + 24, seed=2))
    return path


def _finish(process: subprocess.Popen[str]) -> tuple[int, str]:
    """Exit status and stderr; a process still running after the deadline gets SIGTERM, and
    one that ignores it too is killed and fails the test."""
    try:
        process.wait(EXIT_DEADLINE_S)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(EXIT_DEADLINE_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.communicate()
            pytest.fail("the process ignored SIGTERM")
    _, err = process.communicate()
    return int(process.returncode), err


def _replay(prices: Path, tmp_path: Path, http_port: str) -> subprocess.Popen[str]:
    return run_cli(
        "simulator",
        "replay",
        "--prices",
        str(prices),
        "--day-ahead",
        str(prices),
        "--summary",
        str(tmp_path / "summary.json"),
        "--http-port",
        http_port,
        "--wait-controller-s",
        "0",
        "--broker",
        "mqtt://127.0.0.1:1",  # never reached: the port is checked first
        "--no-progress",
    )


def test_replay_http_port_out_of_range_is_a_usage_error(prices_csv: Path, tmp_path: Path) -> None:
    code, err = _finish(_replay(prices_csv, tmp_path, "99999"))
    assert code == 2 and "65535" in err and "Traceback" not in err, err


def test_replay_http_port_in_use_is_one_line(
    prices_csv: Path, tmp_path: Path, taken_port: int
) -> None:
    code, err = _finish(_replay(prices_csv, tmp_path, str(taken_port)))
    assert code == 2 and "already in use" in err and str(taken_port) in err, err
    assert "Traceback" not in err


def _battery(broker: Broker, *extra: str) -> subprocess.Popen[str]:
    return run_cli(
        "simulator", "battery", "--broker", f"mqtt://{broker.host}:{broker.port}", *extra
    )


@pytest.mark.parametrize("scale", ["0", "-1", "nan", "inf", "1e12"])
def test_battery_time_scale_out_of_bounds_exits_2_without_hanging(
    scale: str, mosquitto: Broker
) -> None:
    """1e12 once walked billions of hours per step and ignored SIGTERM; 0 and -1 ran."""
    code, err = _finish(_battery(mosquitto, "--metrics-port", "0", "--time-scale", scale))
    assert code == 2 and "(0, 3600]" in err and "Traceback" not in err, err


def test_battery_metrics_port_in_use_is_one_line(mosquitto: Broker, taken_port: int) -> None:
    """Needs cli.py to start /metrics with `RealtimeBattery.serve_metrics`."""
    code, err = _finish(_battery(mosquitto, "--metrics-port", str(taken_port)))
    assert code == 2 and "already in use" in err and "Traceback" not in err, err


def test_powerwall_bridge_metrics_port_in_use_is_one_line_before_any_login(
    tmp_path: Path, taken_port: int
) -> None:
    """The port is taken before the gateway is contacted: the error names the setting, not a
    failed login (nothing listens at the configured gateway address)."""
    config = tmp_path / "bridge.toml"
    config.write_text(
        f'state_dir = "{tmp_path / "state"}"\n'
        f'[powerwall]\nhost = "127.0.0.1:{free_port()}"\npassword = "x"\n'
        f"metrics_port = {taken_port}\n"
    )
    code, err = _finish(run_cli("bridge", "powerwall", "--config", str(config)))
    assert code == 2 and "powerwall.metrics_port" in err and "already in use" in err, err
    assert "Traceback" not in err and "log in" not in err


def test_battery_at_the_largest_time_scale_has_metrics_from_the_start_and_stops_on_sigterm(
    mosquitto: Broker, subscriber: Subscriber
) -> None:
    prefix = "rtp-battery/ports"
    metrics_port = free_port()
    process = run_cli(
        "simulator",
        "battery",
        "--broker",
        f"mqtt://{mosquitto.host}:{mosquitto.port}",
        "--metrics-port",
        str(metrics_port),
        "--time-scale",
        "3600",
        env={"RTP_BATTERY_MQTT__TOPIC_PREFIX": prefix},
    )
    topics = Topics(prefix)
    try:
        availability = topics.battery_availability
        wait_until(lambda: subscriber.last(availability) == b"online", 15, "battery online")

        def scrape() -> str:
            url = f"http://127.0.0.1:{metrics_port}/metrics"
            with urllib.request.urlopen(url, timeout=2) as response:
                return str(response.read().decode())

        text = scrape()
        ages = [line for line in text.splitlines() if line.startswith("rtp_battery_sim_state_age")]
        assert ages and "NaN" not in text, ages
        wait_until(lambda: subscriber.last(topics.state), 15, "first state")
        process.send_signal(signal.SIGTERM)
        assert process.wait(EXIT_DEADLINE_S) == 0
        wait_until(lambda: subscriber.last(availability) == b"offline", 5, "offline")
    finally:
        if process.poll() is None:
            process.kill()
        process.communicate()
