"""`rtp-battery bridge powerwall`: drive a real Tesla Powerwall from the command topic
(controller/adapters/powerwall/)."""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import TYPE_CHECKING

from controller.cli.arguments import settings_from

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers

__all__ = ["add_bridge"]


def add_bridge(sub: Subparsers) -> None:
    """The `bridge` command group's parser."""
    group = sub.add_parser("bridge", help="drive a real battery from the command topic")
    inner = group.add_subparsers(dest="bridge", required=True)
    p = inner.add_parser(
        "powerwall",
        help="a Tesla Powerwall through its gateway (pypowerwall); NOT run on hardware here",
        description="Subscribe to the command topic as the battery and drive a Tesla "
        "Powerwall through pypowerwall: [powerwall] strategy = mode (the gateway's "
        "operation mode and reserve, customer password) or dispatch (a timed power setpoint "
        "over v1r TEDAPI, a paired RSA key). Publishes the battery state (charge from the "
        "gateway's state of charge), keeps battery.reserve_percent itself, and gives the "
        "Powerwall back to the owner's mode and reserve on SIGTERM and whenever no valid "
        "command holds. Its metrics are on metrics.host:powerwall.metrics_port (9465). "
        "Needs the powerwall extra: pip install 'rtp-battery[powerwall]'.",
    )
    p.add_argument("--config", type=Path, help="the controller's TOML ($RTP_BATTERY_CONFIG)")
    p.set_defaults(func=_cmd_bridge_powerwall)


def _cmd_bridge_powerwall(args: argparse.Namespace) -> int:
    import threading
    import time

    from controller.adapters.powerwall.bridge import PowerwallBridge
    from controller.adapters.powerwall.gateway import open_gateway
    from controller.adapters.prometheus.bridge_metrics import BridgeMetrics
    from controller.core.battery import PAPER_BATTERY
    from controller.powerwall_bridge import BridgeService, serve_bridge_metrics

    settings = settings_from(args)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    metrics = BridgeMetrics(time.time)
    with serve_bridge_metrics(settings, metrics):  # a taken port fails before the login
        bridge = PowerwallBridge(
            open_gateway(settings.powerwall, settings.state_dir),
            settings.powerwall.strategy,
            PAPER_BATTERY.capacity_kwh,
            PAPER_BATTERY.max_energy_per_hour_kwh,
            settings.battery.reserve_percent,
            settings.powerwall.poll_s,
        )
        return BridgeService(settings, bridge, metrics=metrics).run(stop)
