"""The shipped systemd units agree with each other and with the CLI (deploy/*.service), are
hardened (`systemd-analyze security --offline=yes`, run for real where it is installed), and the
exporters' ports agree with deploy/prometheus.yml."""

from __future__ import annotations

import configparser
import ipaddress
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from controller.cli import build_parser
from controller.settings import load_settings
from simulator.shared_data import REPO_ROOT

DEPLOY = REPO_ROOT / "deploy"


def _unit(name: str) -> configparser.RawConfigParser:
    unit = configparser.RawConfigParser(strict=False)
    unit.optionxform = str  # type: ignore[assignment,method-assign]
    unit.read(DEPLOY / name)
    return unit


def test_the_retrain_runs_as_the_controllers_user_on_its_state_dir() -> None:
    controller, retrain = (
        _unit("rtp-battery-controller.service"),
        _unit("rtp-battery-retrain.service"),
    )
    for key in ("DynamicUser", "User", "StateDirectory", "ProtectSystem"):
        assert retrain["Service"][key] == controller["Service"][key], key


def test_the_retrain_reloads_the_daemon_through_systemd() -> None:
    retrain = _unit("rtp-battery-retrain.service")["Service"]
    assert retrain["ExecStartPost"] == (
        "+/bin/systemctl try-reload-or-restart rtp-battery-controller.service"
    )
    assert "kill" in _unit("rtp-battery-controller.service")["Service"]["ExecReload"]
    assert (DEPLOY / "rtp-battery-retrain.timer").is_file()


def test_the_units_command_lines_parse_with_the_cli() -> None:
    for name in (
        "rtp-battery-controller.service",
        "rtp-battery-retrain.service",
        "rtp-battery-powerwall.service",
    ):
        argv = shlex.split(_unit(name)["Service"]["ExecStart"])
        assert Path(argv[0]).name == "rtp-battery"
        args = build_parser().parse_args(argv[1:])
        assert callable(args.func), name


def test_the_units_environment_turns_the_retrains_own_reload_off(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    value = "[]"
    assert (
        "RTP_BATTERY_RETRAIN__RELOAD_COMMAND=[]"
        in Path(DEPLOY / "rtp-battery-retrain.service").read_text()
    )
    monkeypatch.setenv("RTP_BATTERY_RETRAIN__RELOAD_COMMAND", value)
    settings = load_settings(None, state_dir=tmp_path)
    assert settings.retrain.reload_command == []


SERVICES = sorted(path.name for path in DEPLOY.glob("*.service"))
"""Every service unit shipped (the timer has no process to score: it starts the retrain's)."""
MAX_EXPOSURE = 2.0
EXPOSURE = re.compile(r"Overall exposure level for \S+: (\d+\.\d+)")


def _exposure(path: Path) -> float:
    """`systemd-analyze security --offline=yes`'s overall score for a unit file."""
    done = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    found = EXPOSURE.search(done.stdout + done.stderr)
    assert found, f"no exposure for {path.name}: {done.stdout}{done.stderr}"
    return float(found.group(1))


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
@pytest.mark.parametrize("name", SERVICES)
def test_every_unit_is_hardened_to_an_exposure_of_at_most_2(name: str) -> None:
    """The Powerwall unit, which holds the gateway's password, scored 5.0 MEDIUM."""
    assert len(SERVICES) >= 4
    assert _exposure(DEPLOY / name) <= MAX_EXPOSURE


def test_the_bridge_reaches_the_gateways_lan_but_not_the_internet() -> None:
    """Hardened without cutting it off: Internet sockets, loopback, and every private LAN range
    a gateway may sit in (192.168.91.1 is the Powerwall's own Wi-Fi address), nothing public."""
    service = _unit("rtp-battery-powerwall.service")["Service"]
    assert {"AF_INET", "AF_INET6"} <= set(service["RestrictAddressFamilies"].split())
    assert service["IPAddressDeny"] == "any"
    words = service["IPAddressAllow"].split()
    named = {"localhost": ["127.0.0.0/8", "::1/128"], "link-local": ["169.254.0.0/16", "fe80::/10"]}
    allowed = [ipaddress.ip_network(net) for word in words for net in named.get(word, [word])]

    def reachable(address: str) -> bool:
        ip = ipaddress.ip_address(address)
        return any(ip.version == net.version and ip in net for net in allowed)

    for lan in ("127.0.0.1", "192.168.91.1", "192.168.1.50", "10.0.0.2", "172.20.1.1", "fd12::5"):
        assert reachable(lan), lan
    for public in ("8.8.8.8", "1.1.1.1", "2606:4700::1111", "34.117.1.1"):
        assert not reachable(public), public


def test_each_exporter_has_its_own_port_and_prometheus_scrapes_each() -> None:
    """The simulated battery served on 9465, the bridge's default, so the bridge's scrape job
    read the simulator's metrics (and the two could not run side by side on one host)."""
    settings = load_settings(None)
    simulator = build_parser().parse_args(["simulator", "battery"]).metrics_port
    ports = {
        "controller": settings.metrics.port,
        "bridge": settings.powerwall.metrics_port,
        "simulator": simulator,
    }
    assert len(set(ports.values())) == 3, ports
    assert _scrape_jobs() == {
        "rtp-battery-controller": ports["controller"],
        "rtp-battery-powerwall-bridge": ports["bridge"],
        "rtp-battery-simulator": ports["simulator"],
    }


def _scrape_jobs() -> dict[str, int]:
    """deploy/prometheus.yml's jobs and the one 127.0.0.1 port each scrapes."""
    text = (DEPLOY / "prometheus.yml").read_text()
    jobs = re.findall(r'job_name: (\S+)\n(?:\s+.*\n)*?\s+- targets: \["127\.0\.0\.1:(\d+)"\]', text)
    return {job: int(port) for job, port in jobs}
