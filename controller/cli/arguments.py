"""Argument types and settings loading shared by the command groups.

Each raises what the CLI turns into one line and exit 2 (argparse's own errors, or a
`UsageError`/`RtpBatteryError` caught in `main`). Heavy modules are imported inside the
functions so `--help` stays instant.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from controller.settings import ControllerSettings

    Subparsers = argparse._SubParsersAction[argparse.ArgumentParser]
    """What `add_subparsers` returns: each command group adds its parser to it."""

__all__ = [
    "Subparsers",
    "UsageError",
    "finite_float",
    "port_number",
    "quiet_scheduler",
    "settings_from",
    "time_scale",
]


class UsageError(ValueError):
    """A command-line value that parses but cannot be used (argparse's own errors exit 2 too)."""


def finite_float(text: str) -> float:
    """argparse type: a finite number (nan and inf are usage errors, not inputs)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def time_scale(text: str) -> float:
    """argparse type of --time-scale."""
    from simulator.world.realtime_battery import time_scale_argument

    return time_scale_argument(text)


def port_number(text: str) -> int:
    """argparse type of a port option: 0..65535."""
    from simulator.world.comed_api import port_number as check

    return check(text)


def settings_from(args: argparse.Namespace) -> ControllerSettings:
    """Load and validate the settings of `--config` (and the environment); set up logging."""
    from controller.settings import load_settings

    settings = load_settings(args.config)
    logging.basicConfig(
        level=settings.log_level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    quiet_scheduler(settings.log_level)
    return settings


def quiet_scheduler(log_level: str) -> None:
    """APScheduler's INFO lines ("Running job…", "…executed successfully") are two a minute at
    the 5-minute cadence — most of a day's log; they show at DEBUG only. Its warnings and
    errors (a missed or failed tick) always show, and the daemon counts them too."""
    if logging.getLevelName(log_level) > logging.DEBUG:
        logging.getLogger("apscheduler").setLevel(logging.WARNING)
