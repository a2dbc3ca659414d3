"""`rtp-battery simulator battery | replay`: the simulated Powerwall and the historic replay."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from controller.cli.arguments import (
    UsageError,
    port_number,
    settings_from,
    time_scale,
)

if TYPE_CHECKING:
    from controller.cli.arguments import Subparsers
    from controller.core.home_energy import HomeEnergy
    from controller.settings import ControllerSettings

__all__ = ["add_simulator"]


def add_simulator(sub: Subparsers) -> None:
    """The `simulator` command group's parser."""
    p = sub.add_parser(
        "simulator",
        help="the simulated Powerwall and the historic-year replay",
        description="A Powerwall stand-in on MQTT (wall clock) and a lockstep "
        "replay of a historic price series that plays ComEd's API, the clock and "
        'the battery for the real controller (run it with clock = "mqtt"). '
        "MQTT settings come from the same --config / RTP_BATTERY_* as the "
        "controller.",
    )
    ssub = p.add_subparsers(dest="simulator_command", required=True)
    _add_battery(ssub)
    _add_replay(ssub)
    _add_comed_api(ssub)


def _common(q: argparse.ArgumentParser) -> None:
    q.add_argument("--config", type=Path, help="TOML config ($RTP_BATTERY_CONFIG)")
    q.add_argument("--broker", help="mqtt://HOST:PORT (overrides the config)")
    q.add_argument(
        "--state-dir",
        type=Path,
        help="persist the battery's charge here (default: fresh, in memory)",
    )


def _add_battery(ssub: Subparsers) -> None:
    bat = ssub.add_parser("battery", help="run the simulated battery on the wall clock")
    _common(bat)
    bat.add_argument(
        "--time-scale",
        type=time_scale,
        default=1.0,
        help="simulated s per real s, in (0, 3600] (default 1)",
    )
    bat.add_argument(
        "--metrics-port",
        type=port_number,
        default=9466,  # 9464 is the controller's, 9465 the Powerwall bridge's
        help="/metrics port on metrics.host (default 9466; 0: off)",
    )
    bat.set_defaults(func=_cmd_simulator_battery)


def _add_comed_api(ssub: Subparsers) -> None:
    api = ssub.add_parser(
        "comed-api",
        help="serve ComEd's API from price files on 127.0.0.1 (no internet needed)",
        description="Serve ComEd's 5-minute feed (and, with --day-ahead, its day-ahead feed) "
        "from price files on 127.0.0.1, as the replay's stand-in does. With --now it is frozen "
        "at that instant: prints after it are not served. With --shift-to-now it plays the "
        "files on the system clock: moved forward by whole weeks (weekdays kept) so that they "
        "end tomorrow or within a week after, each print served once its publication time "
        "(--publication-delay-s after its interval) has passed, each day-ahead day from 16:30 "
        "Chicago the day before — the controller's `controller run` on the system clock can "
        "then be tried by hand (docs/RUN_BY_HAND.md). Point comed.base_url at "
        "http://127.0.0.1:PORT/api to try `prices fetch`, `retrain` or the controller without "
        "reaching ComEd. Runs until Ctrl-C / SIGTERM.",
    )
    api.add_argument(
        "--prices", type=Path, required=True, help="an hourly or a 5-minute price file"
    )
    api.add_argument("--day-ahead", type=Path, help="a day-ahead price file to serve too")
    when = api.add_mutually_exclusive_group(required=True)
    when.add_argument("--now", help="the instant it plays, ISO UTC (within the prices' range)")
    when.add_argument(
        "--shift-to-now",
        action="store_true",
        help="play the files on the system clock, shifted by whole weeks to end after today",
    )
    api.add_argument(
        "--publication-delay-s",
        type=int,
        default=300,
        help="a print is served this long after its interval ends (default 300, as "
        "prices.publication_delay_s)",
    )
    api.add_argument("--port", type=port_number, default=8089, help="port (default 8089)")
    api.set_defaults(func=_cmd_simulator_comed_api)


def _cmd_simulator_comed_api(args: argparse.Namespace) -> int:
    import signal
    import threading
    import time
    from collections.abc import Callable

    from controller.core.timestamps import parse_iso_utc
    from controller.price_files import (
        is_print_file,
        load_day_ahead_file,
        load_price_file,
        load_print_file,
        require_within,
    )
    from simulator.world.comed_api import ComedApiServer, shift_to_now
    from simulator.world.replay_api import prints_for_hours

    if args.publication_delay_s < 0:
        raise UsageError(f"--publication-delay-s {args.publication_delay_s}: must be >= 0")
    if is_print_file(args.prices):
        points = load_print_file(args.prices).points()
    else:
        points = prints_for_hours(load_price_file(args.prices))
    day_ahead = load_day_ahead_file(args.day_ahead) if args.day_ahead else None
    clock: Callable[[], float]
    if args.shift_to_now:
        shifted = shift_to_now(points, day_ahead, time.time(), str(args.prices))
        points, day_ahead, clock = shifted.points, shifted.day_ahead, time.time
        playing = f"on the system clock, {shifted.describe()}"
    else:
        now_utc = float(parse_iso_utc(args.now))
        require_within(points, now_utc, str(args.prices), "--now")
        clock, playing = (lambda: now_utc), f"as of {args.now}"
    server = ComedApiServer(
        points,
        now_utc=clock,
        port=args.port,
        day_ahead=day_ahead,
        publication_delay_s=args.publication_delay_s,
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with server:
        print(f"serving ComEd's API at {server.base_url} {playing}", flush=True)
        stop.wait()
    return 0


def _add_replay(ssub: Subparsers) -> None:
    rep = ssub.add_parser(
        "replay",
        help="replay a price series in lockstep with the controller",
        description="Serve a ComEd-compatible API on 127.0.0.1 that reveals prices up to the "
        "simulated now, advance the simulated clock one step of the profile's cadence (an hour, "
        "a 5- or 15-minute step) at a time on …/sim/clock, apply each step's command to the "
        "simulated battery, then write the step-by-step ledger (CSV) and a summary (JSON: "
        "profit_usd, optimum_usd, pct_of_optimum, hours, missed_hours, ledger).",
    )
    _common(rep)
    rep.add_argument(
        "--prices",
        type=Path,
        required=True,
        help="hourly price CSV (gap-free), or a 5-minute file: its real prints are served and "
        "its hourly means traded",
    )
    rep.add_argument(
        "--day-ahead",
        type=Path,
        help="day-ahead price CSV served on rrtp/ServletFeed (needed by day-ahead profiles; "
        "the same file as --prices for a day-ahead-priced series)",
    )
    rep.add_argument(
        "--load",
        type=Path,
        help="the home the simulated battery sits in: a load CSV or Green Button download "
        "(docs/HOME.md), 5-minute intervals for reads the controller matches exactly; needed by "
        "home profiles (da5-home)",
    )
    rep.add_argument("--start", help="first hour to decide, ISO UTC (default: the 49th hour)")
    rep.add_argument("--end", help="end (exclusive), ISO UTC (default: the series end)")
    rep.add_argument("--summary", type=Path, required=True, help="summary JSON path")
    rep.add_argument("--ledger", type=Path, help="ledger CSV (default: beside the summary)")
    _add_replay_waits(rep)
    rep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    rep.set_defaults(func=_cmd_simulator_replay)


def _add_replay_waits(rep: argparse.ArgumentParser) -> None:
    """The replay's port, its waits for the controller, and its faults."""
    rep.add_argument(
        "--http-port",
        type=port_number,
        default=8089,
        help="port of the ComEd-compatible API on 127.0.0.1 (default 8089)",
    )
    rep.add_argument(
        "--hour-timeout-s",
        type=float,
        default=10.0,
        help="real seconds to wait for an hour's command before idling",
    )
    rep.add_argument(
        "--wait-controller-s",
        type=float,
        default=60.0,
        help="wait this long for the controller to be online before starting",
    )
    rep.add_argument(
        "--attempt-wait-s",
        type=float,
        default=2.0,
        help="real seconds to wait for a command before the HH:14 retry",
    )
    rep.add_argument(
        "--faults",
        type=Path,
        help="fault schedule JSON (simulator/faults/schedule.py): price-feed faults to serve",
    )


def simulator_settings(args: argparse.Namespace) -> ControllerSettings:
    """The settings, with `--broker mqtt://HOST:PORT` overriding the MQTT host and port."""
    from urllib.parse import urlparse

    settings = settings_from(args)
    if args.broker:
        url = urlparse(args.broker)
        if url.scheme not in ("mqtt", "mqtts") or not url.hostname:
            raise ValueError(f"--broker {args.broker!r}: expected mqtt://HOST:PORT")
        settings.mqtt.host = url.hostname
        settings.mqtt.port = url.port or (8883 if url.scheme == "mqtts" else 1883)
    return settings


def _cmd_simulator_battery(args: argparse.Namespace) -> int:
    import signal
    import threading

    from controller.core.profiles import get_profile
    from controller.stores.client_id import install_client_id
    from controller.wire.topics import Topics
    from simulator.world.battery_device import BatteryDevice
    from simulator.world.realtime_battery import RealtimeBattery

    settings = simulator_settings(args)
    device = BatteryDevice(get_profile(settings.policy.resolved_profile()).battery, args.state_dir)
    sim = RealtimeBattery(
        device,
        settings.mqtt,
        Topics(settings.topic_prefix),
        install_client_id(f"rtp-battery-battery-{settings.site_id}", args.state_dir),
        args.time_scale,
    )
    if args.metrics_port:
        sim.serve_metrics(settings.metrics.host, args.metrics_port)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    sim.run(stop)
    return 0


def _home_load(path: Path | None) -> HomeEnergy | None:
    """The replay's --load file (None without one)."""
    if path is None:
        return None
    from controller.home_files import load_home_file

    return load_home_file(path)


def _cmd_simulator_replay(args: argparse.Namespace) -> int:
    import json

    from controller.core.profiles import get_profile
    from controller.price_files import (
        is_print_file,
        load_day_ahead_file,
        load_price_file,
        load_print_file,
    )
    from simulator.faults.schedule import FaultSchedule
    from simulator.world.replay import Replay, decided_range, replay_config, wait_for_controller

    settings = simulator_settings(args)
    profile = get_profile(settings.policy.resolved_profile())
    prints = load_print_file(args.prices) if is_print_file(args.prices) else None
    series = prints.whole_hours().hourly() if prints is not None else load_price_file(args.prices)
    series.require_no_gaps()

    first, last = decided_range(series, args.start, args.end, profile.observation.n_prices)
    replay = Replay(
        replay_config(
            settings,
            series,
            first,
            last,
            args.ledger or args.summary.with_name(args.summary.stem + "_ledger.csv"),
            summary_path=args.summary,
            state_dir=args.state_dir,
            http_port=args.http_port,
            hour_timeout_s=args.hour_timeout_s,
            attempt_wait_s=args.attempt_wait_s,
            progress=not args.no_progress,
            faults=FaultSchedule.load(args.faults) if args.faults else None,
            day_ahead=load_day_ahead_file(args.day_ahead) if args.day_ahead else None,
            prints=prints,
            home_load=_home_load(args.load),
        )
    )
    replay.start()
    print(f"ComEd-compatible API at {replay.base_url}; waiting for the controller", file=sys.stderr)
    try:
        wait_for_controller(replay, args.wait_controller_s)
        result = replay.run()
    finally:
        replay.stop()
    print(json.dumps(result.as_dict(), indent=2))
    return 0
