"""The `rtp-battery` command line: one module per command group; a handler parses, calls the
layer that does the work, and prints. Heavy imports (torch, SB3) happen inside each command so
`--help` stays instant; every known failure exits 2 with one line saying what to do. The CLI is
the composition root: the only part of `controller` that may import `simulator`
(docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from controller.cli import (
    bridge,
    controller,
    demo,
    evaluate,
    prices,
    report,
    retrain,
    savings,
    simulator,
    train,
)
from controller.cli.arguments import UsageError
from controller.errors import RtpBatteryError

__all__ = ["UsageError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (also used to test --help)."""
    parser = argparse.ArgumentParser(
        prog="rtp-battery",
        description="Home-battery controller for ComEd Hourly Pricing: train and evaluate DQN "
        "policies against the perfect-foresight optimum and forecasting baselines, and fetch "
        "ComEd prices.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    train.add_train(sub)
    evaluate.add_evaluate(sub)
    prices.add_prices(sub)
    controller.add_controller(sub)
    simulator.add_simulator(sub)
    demo.add_demo(sub)
    report.add_report(sub)
    retrain.add_retrain(sub)
    bridge.add_bridge(sub)
    savings.add_savings(sub)
    savings.add_home(sub)
    return parser


EXTRAS = {"amqtt": "sim", "pvlib": "sim"}
"""Optional packages by the install extra that brings them (pyproject.toml)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rtp-battery` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (RtpBatteryError, ValueError, TimeoutError, ConnectionError) as error:
        print(f"rtp-battery: error: {error}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as error:
        extra = EXTRAS.get((error.name or "").split(".")[0])
        if extra is None:
            raise
        print(
            f"rtp-battery: error: this command needs the optional package {error.name!r}: "
            f"pip install 'rtp-battery[{extra}]' (or `make install`, which installs every extra)",
            file=sys.stderr,
        )
        return 2


if __name__ == "__main__":
    sys.exit(main())
