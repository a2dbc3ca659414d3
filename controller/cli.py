"""The `rtp-battery` command line. Heavy imports (torch, SB3) happen inside each command so
`--help` stays instant; every known failure exits 2 with one line saying what to do."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from controller.adapters.comed.feed import COMED_API_URL
from controller.errors import RtpBatteryError

if TYPE_CHECKING:
    from datetime import datetime

    from controller.settings import ControllerSettings


def _add_train(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "train",
        help="train a DQN agent on a price series (paper protocol or a better profile)",
        description="Train a DQN agent. --profile paper (default) with --trainer sb3 is the "
        "paper protocol on stock SB3: SB3 defaults, lr 1e-4, the series on a loop, greedy "
        "full-series evaluation every --eval-every steps, best evaluation kept. --trainer fast "
        "runs the same algorithm ~9x faster (simulator/training/fast_dqn.py) and is the only "
        "trainer for the other profiles (hist, da, da-nohint, da-lossy; see "
        "controller/core/profiles.py). With --validate-from the checkpoint is chosen on the "
        "hours from then on (to --validate-until) and training uses the hours before. "
        "Writes a model bundle OUT/{policy.zip,manifest.json}.",
    )
    p.add_argument("--prices", type=Path, required=True, help="training price CSV (gap-free)")
    p.add_argument("--out", type=Path, required=True, help="bundle directory to write")
    p.add_argument("--steps", type=int, default=200_000, help="training steps (default 200000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--eval-every",
        type=int,
        default=10_000,
        help="greedy evaluation interval in steps (default 10000)",
    )
    p.add_argument("--learning-rate", type=float, default=1e-4, help="Adam lr (default 1e-4)")
    p.add_argument(
        "--profile", default="paper", help="MDP profile: paper (default), hist, da, … or lossy"
    )
    p.add_argument(
        "--trainer",
        choices=("sb3", "fast"),
        help="sb3 = stock SB3 DQN.learn (paper profile only); fast = the same algorithm on "
        "observation tables (default for every profile but paper)",
    )
    p.add_argument(
        "--day-ahead",
        type=Path,
        help="day-ahead price CSV for day-ahead profiles ('same' = a day-ahead-priced series)",
    )
    p.add_argument("--validate-from", help="ISO UTC start of the validation hours (fast trainer)")
    p.add_argument("--validate-until", help="ISO UTC end of the validation hours (default: end)")
    p.add_argument("--name", default="", help="bundle name (default: OUT's directory name)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_train)


def _cmd_train(args: argparse.Namespace) -> int:
    from simulator.training.train import TrainConfig, train

    trainer = args.trainer or ("sb3" if args.profile == "paper" else "fast")
    if trainer == "fast":
        return _train_fast(args)
    if args.profile not in ("paper", "tod", "lossy") or args.day_ahead or args.validate_from:
        raise ValueError(
            "--trainer sb3 runs the paper protocol on one whole series; use --trainer fast "
            "for other profiles, --day-ahead and --validate-from"
        )
    manifest = train(
        TrainConfig(
            prices=args.prices,
            out=args.out,
            steps=args.steps,
            seed=args.seed,
            eval_every=args.eval_every,
            learning_rate=args.learning_rate,
            profile=args.profile,
            name=args.name,
            progress=not args.no_progress,
        )
    )
    ev = manifest.evaluation
    print(
        f"wrote {args.out}: best greedy evaluation ${ev['best_profit_usd']:.2f} at step "
        f"{ev['best_step']} = {ev['best_pct_of_optimum']:.1f} % of the perfect-foresight "
        f"optimum (${ev['optimum_usd']:.2f})"
    )
    return 0


def _train_fast(args: argparse.Namespace) -> int:
    import dataclasses

    from controller.core.market import Market
    from controller.core.profiles import get_profile
    from controller.price_files import load_price_file, price_file_sha256
    from simulator.evaluation.markets import day_ahead_for, period
    from simulator.training.agents import AgentRun, settings_for, train_agent

    series = load_price_file(args.prices)
    day_ahead = None
    if args.day_ahead is not None:
        day_ahead = day_ahead_for(series, args.day_ahead)
    market = Market(series, day_ahead, series.name)
    if args.validate_from:
        train_period = period(market, None, args.validate_from)
        validation = period(market, args.validate_from, args.validate_until)
    else:
        train_period = validation = period(market, None, None)
    run = AgentRun(
        args.profile,
        train_period,
        validation,
        args.seed,
        args.steps,
        args.eval_every,
        price_file_sha256(args.prices),
        dataclasses.replace(
            settings_for(get_profile(args.profile)), learning_rate=args.learning_rate
        ),
    )
    manifest = train_agent(run, args.out, progress=not args.no_progress, name=args.name)
    ev = manifest.evaluation
    print(
        f"wrote {args.out}: profile {args.profile}, best validation "
        f"${ev['best_validation_usd']:.2f} at step {ev['best_step']} on {ev['validation_period']} "
        f"(trained in {ev['train_wall_s']:.0f} s)"
    )
    return 0


def _add_evaluate(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "evaluate",
        help="compare models, baselines and the optimum",
        description="For each price series: the perfect-foresight optimum, every "
        "causal baseline and every model, in $ and %% of perfect, with the paper's "
        "normalised cross-test score for models. With no --models it reports the "
        "optimum and the baselines.",
    )
    p.add_argument("--prices", type=Path, nargs="+", required=True, help="price CSV file(s)")
    p.add_argument("--models", type=Path, nargs="*", default=[], help="model bundle dir(s)")
    p.add_argument(
        "--day-ahead",
        type=Path,
        nargs="+",
        help="day-ahead price CSV per --prices file ('same' = the series is day-ahead-priced); "
        "adds the day-ahead MPC baseline and is required by day-ahead profiles (da)",
    )
    p.add_argument(
        "--profile",
        help="MDP profile (default: the one the --models bundles were trained for, as the "
        "daemon does; paper without --models)",
    )
    p.add_argument("--json", type=Path, help="write the report as JSON here")
    p.add_argument("--markdown", type=Path, help="write the table as Markdown here")
    p.add_argument("--plots", type=Path, help="write PNG figures into this directory")
    p.add_argument(
        "--day",
        help="local (America/Chicago) day YYYY-MM-DD for the day plot "
        "(default: the day with the widest price range in the first series)",
    )
    p.set_defaults(func=_cmd_evaluate)


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from controller.core.profiles import get_profile
    from simulator.evaluation import evaluate as ev

    profile = get_profile(args.profile or _bundles_profile(args.models))
    report = ev.evaluate(args.prices, ev.load_models(args.models, profile), profile, args.day_ahead)
    print(ev.format_table(report))
    if args.json:
        ev.write_json(report, args.json)
        print(f"wrote {args.json}")
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(ev.format_markdown(report), encoding="utf-8")
        print(f"wrote {args.markdown}")
    if args.plots:
        from simulator.evaluation import plots

        for path in plots.write_all(report, args.models, args.plots, args.day):
            print(f"wrote {path}")
    return 0


def _bundles_profile(bundles: Sequence[Path]) -> str:
    """The profile every bundle's manifest names (paper when there are none)."""
    from controller.bundle import read_manifest

    profiles = {read_manifest(bundle).profile for bundle in bundles}
    if len(profiles) > 1:
        raise ValueError(
            f"the --models bundles were trained for different profiles {sorted(profiles)}; "
            "evaluate one profile at a time (or pass --profile)"
        )
    return profiles.pop() if profiles else "paper"


def _add_prices(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("prices", help="get ComEd prices")
    prices_sub = p.add_subparsers(dest="prices_command", required=True)
    f = prices_sub.add_parser(
        "fetch",
        help="download ComEd 5-minute prices and write an hourly price CSV",
        description="Download ComEd Hourly Pricing 5-minute prices (type=5minutefeed with "
        "datestart/dateend in America/Chicago time) for local days START..END inclusive, month by "
        "month, average them to hourly prices and write OUT/comed_hourly_START_END.csv. Complete "
        "months are cached under OUT/cache (or --cache-dir), so a re-run downloads nothing. "
        "With --day-ahead it downloads ComEd's day-ahead prices instead (rrtp/ServletFeed "
        "type=daynexttoday, one request per day) into OUT/comed_day_ahead_hourly_START_END.csv "
        "— the input of the day-ahead profiles (da).",
    )
    f.add_argument(
        "--day-ahead", action="store_true", help="fetch the day-ahead prices of those days"
    )
    f.add_argument("--start", required=True, help="first local day, YYYY-MM-DD")
    f.add_argument("--end", required=True, help="last local day, YYYY-MM-DD (inclusive)")
    f.add_argument("--out", type=Path, required=True, help="output directory")
    f.add_argument(
        "--base-url",
        default=COMED_API_URL,
        help="API base URL (default ComEd's; point it at a simulator or fixture server)",
    )
    f.add_argument("--cache-dir", type=Path, help="month cache directory (default OUT/cache)")
    f.add_argument(
        "--interval-stamp",
        choices=["end", "start"],
        default="end",
        help="whether a 5-minute print's millisUTC marks the end (default) or start "
        "of its interval",
    )
    f.add_argument("--timeout", type=float, default=30.0, help="read timeout in seconds")
    f.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    f.set_defaults(func=_cmd_prices_fetch)


def _cmd_prices_fetch(args: argparse.Namespace) -> int:
    from controller.adapters.comed.archive import FetchOptions, fetch_day_ahead_to_csv, fetch_to_csv

    fetch = fetch_day_ahead_to_csv if args.day_ahead else fetch_to_csv
    path = fetch(
        FetchOptions(
            start_day=args.start,
            end_day=args.end,
            out_dir=args.out,
            base_url=args.base_url,
            cache_dir=args.cache_dir,
            interval_stamp=args.interval_stamp,
            read_timeout_s=args.timeout,
            progress=not args.no_progress,
        )
    )
    print(f"wrote {path}")
    return 0


def _add_controller(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "controller",
        help="the live controller daemon",
        description="The hourly controller: ComEd prices → observation → DQN "
        "policy → MQTT command. Settings come from --config FILE (TOML, or "
        "$RTP_BATTERY_CONFIG) and RTP_BATTERY_* environment variables; see "
        "deploy/controller.toml.example for every key.",
    )
    csub = p.add_subparsers(dest="controller_command", required=True)
    run = csub.add_parser("run", help="run the daemon (systemd: Type=notify)")
    check = csub.add_parser("check-config", help="validate and print the effective config")
    once = csub.add_parser(
        "decide-once",
        help="decide the current (or --now) hour and print why",
        description="Decide one hour and print the decision as JSON (hour, "
        "action, reason, model, prices used). Publishes the command unless "
        "--dry-run; a dry run needs no broker and writes no ledger row.",
    )
    for q in (run, check, once):
        q.add_argument("--config", type=Path, help="TOML config file ($RTP_BATTERY_CONFIG)")
    once.add_argument("--now", help="ISO 8601 time with offset (default: now)")
    once.add_argument(
        "--charge-kwh",
        type=_finite_float,
        help="battery charge to assume, in [0, the profile's capacity] (default: wait for "
        "…/battery/state)",
    )
    once.add_argument("--dry-run", action="store_true", help="publish nothing, need no broker")
    once.add_argument(
        "--wait-state-s",
        type=_finite_float,
        default=5.0,
        help="how long to wait for the battery state (default 5 s)",
    )
    run.set_defaults(func=_cmd_controller_run)
    check.set_defaults(func=_cmd_check_config)
    once.set_defaults(func=_cmd_decide_once)


def _finite_float(text: str) -> float:
    """argparse type: a finite number (nan and inf are usage errors, not inputs)."""
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _settings(args: argparse.Namespace) -> ControllerSettings:
    from controller.settings import load_settings

    settings = load_settings(args.config)
    logging.basicConfig(
        level=settings.log_level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
    )
    return settings


def _cmd_controller_run(args: argparse.Namespace) -> int:
    import signal
    import threading

    from controller.daemon import run

    settings = _settings(args)
    stop, reload = threading.Event(), threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGHUP, lambda *_: reload.set())  # systemctl reload: a new bundle
    return run(settings, stop, reload)


def _cmd_check_config(args: argparse.Namespace) -> int:
    import json

    from controller.adapters.policy.loader import Sb3DqnPolicy
    from controller.core.profiles import get_profile
    from controller.stores.state_dir import check_state_dir

    settings = _settings(args)
    print(json.dumps(settings.masked(), indent=2))
    check_state_dir(settings.state_dir)
    print(f"state dir {settings.state_dir}: ok (a writable directory)")
    bundle = settings.policy.model_dir
    policy = Sb3DqnPolicy.load(bundle, get_profile(settings.policy.resolved_profile()))
    manifest = policy.manifest
    assert manifest is not None
    print(
        f"model bundle {bundle}: ok ({manifest.name}, profile {manifest.profile}, network "
        f"{manifest.resolved_network(get_profile(manifest.profile)).kind}, sha256 "
        f"{manifest.policy_sha256[:12]}…, weights loaded)"
    )
    return 0


def _cmd_decide_once(args: argparse.Namespace) -> int:
    from datetime import UTC, datetime

    settings = _settings(args)
    now = (
        datetime.now(UTC)
        if args.now is None
        else datetime.fromisoformat(args.now.replace("Z", "+00:00"))
    )
    if now.tzinfo is None:
        raise ValueError("--now needs a UTC offset, e.g. 2025-06-01T17:02:00Z")
    if args.dry_run:
        return _decide_once(args, settings, now)
    from controller.stores.instance_lock import acquire_instance_lock

    with acquire_instance_lock(settings.state_dir):  # never beside a running daemon
        return _decide_once(args, settings, now)


def _decide_once(args: argparse.Namespace, settings: ControllerSettings, now: datetime) -> int:
    import json

    from controller.control_loop import decision_record
    from controller.daemon import build

    parts = build(
        settings,
        with_bus=not args.dry_run,
        decide_by_s=0,
        ledger_path=Path(":memory:") if args.dry_run else None,
        one_off=True,
    )
    capacity_kwh = parts.loop.profile.battery.capacity_kwh
    if args.charge_kwh is not None and not 0 <= args.charge_kwh <= capacity_kwh:
        parts.close()
        raise UsageError(
            f"--charge-kwh {args.charge_kwh}: must lie in [0, {capacity_kwh}] (the capacity of "
            f"profile {parts.loop.profile.name!r})"
        )
    try:
        if parts.bus is not None:
            parts.bus.start()
            if args.charge_kwh is None:
                parts.bus.wait_ready(args.wait_state_s)
            else:
                parts.bus.connected.wait(args.wait_state_s)
        parts.comed.begin_tick(settings.comed.tick_deadline_s)
        result = parts.loop.tick(now, charge_kwh_override=args.charge_kwh)
        assert result.decision is not None
        record = decision_record(result.decision) | {
            "published": result.published,
            "new": result.new,
        }
        print(json.dumps(record, indent=2))
    finally:
        if parts.bus is not None:
            parts.bus.stop()
        parts.close()
    return 0


def _add_simulator(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    bat = ssub.add_parser("battery", help="run the simulated battery on the wall clock")
    rep = ssub.add_parser(
        "replay",
        help="replay a price series in lockstep with the controller",
        description="Serve a ComEd-compatible API on 127.0.0.1 that reveals "
        "prices up to the simulated now, advance the simulated clock one hour "
        "at a time on …/sim/clock, apply each hour's command to the simulated "
        "battery, then write the hour-by-hour ledger (CSV) and a summary "
        "(JSON: profit_usd, optimum_usd, pct_of_optimum, hours, missed_hours, "
        "ledger).",
    )
    for q in (bat, rep):
        q.add_argument("--config", type=Path, help="TOML config ($RTP_BATTERY_CONFIG)")
        q.add_argument("--broker", help="mqtt://HOST:PORT (overrides the config)")
        q.add_argument(
            "--state-dir",
            type=Path,
            help="persist the battery's charge here (default: fresh, in memory)",
        )
    bat.add_argument(
        "--time-scale",
        type=_time_scale,
        default=1.0,
        help="simulated s per real s, in (0, 3600] (default 1)",
    )
    bat.add_argument("--metrics-port", type=_port, default=9465, help="/metrics port (0: off)")
    rep.add_argument("--prices", type=Path, required=True, help="hourly price CSV (gap-free)")
    rep.add_argument(
        "--day-ahead",
        type=Path,
        help="day-ahead price CSV served on rrtp/ServletFeed (needed by day-ahead profiles; "
        "the same file as --prices for a day-ahead-priced series)",
    )
    rep.add_argument("--start", help="first hour to decide, ISO UTC (default: the 49th hour)")
    rep.add_argument("--end", help="end (exclusive), ISO UTC (default: the series end)")
    rep.add_argument("--summary", type=Path, required=True, help="summary JSON path")
    rep.add_argument("--ledger", type=Path, help="ledger CSV (default: beside the summary)")
    rep.add_argument(
        "--http-port",
        type=_port,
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
    rep.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    bat.set_defaults(func=_cmd_simulator_battery)
    rep.set_defaults(func=_cmd_simulator_replay)


def _time_scale(text: str) -> float:
    """argparse type of --time-scale (imported here so --help stays instant)."""
    from simulator.world.realtime_battery import time_scale_argument

    return time_scale_argument(text)


def _port(text: str) -> int:
    """argparse type of a port option: 0..65535 (imported here so --help stays instant)."""
    from simulator.world.comed_api import port_number

    return port_number(text)


def _sim_settings(args: argparse.Namespace) -> ControllerSettings:
    from urllib.parse import urlparse

    settings = _settings(args)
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

    from controller.adapters.mqtt.bus import Topics
    from controller.core.profiles import get_profile
    from simulator.world.battery_device import BatteryDevice
    from simulator.world.realtime_battery import RealtimeBattery

    settings = _sim_settings(args)
    device = BatteryDevice(get_profile(settings.policy.resolved_profile()).battery, args.state_dir)
    sim = RealtimeBattery(
        device,
        settings.mqtt,
        Topics(settings.topic_prefix),
        f"rtp-battery-battery-{settings.site_id}",
        args.time_scale,
    )
    if args.metrics_port:
        sim.serve_metrics(settings.metrics.host, args.metrics_port)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    sim.run(stop)
    return 0


def _cmd_simulator_replay(args: argparse.Namespace) -> int:
    import json

    from controller.core.profiles import get_profile
    from controller.core.timestamps import parse_iso_utc
    from controller.price_files import load_price_file
    from simulator.faults.schedule import FaultSchedule
    from simulator.world.replay import Replay, replay_config, wait_for_controller

    settings = _sim_settings(args)
    profile = get_profile(settings.policy.resolved_profile())
    series = load_price_file(args.prices)
    series.require_no_gaps()

    def index(text: str | None, default: int) -> int:
        if text is None:
            return default
        moment = parse_iso_utc(text if "T" in text else f"{text}T00:00:00Z")
        return max(0, min(len(series), -(-(moment - series.start_utc) // 3600)))

    first = max(index(args.start, profile.observation.n_prices), profile.observation.n_prices)
    last = index(args.end, len(series))
    if last <= first:
        raise ValueError(
            f"nothing to replay: --start/--end select no hour after the first "
            f"{profile.observation.n_prices} (history) hours of {args.prices}"
        )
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
            day_ahead=load_price_file(args.day_ahead) if args.day_ahead else None,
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


def _add_demo(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        help="the whole live loop in one command",
        description="Start an embedded MQTT broker (or use --broker), the replay "
        "and the real controller with the bundled model; replay a price series "
        "at full speed; print the result next to the optimum, the baselines and "
        "the offline evaluation of the same model; write a PNG.",
    )
    p.add_argument(
        "--prices",
        default="comed:last-30d",
        help="FILE | synthetic | comed:last-30d (default; falls back to synthetic "
        "when ComEd is unreachable)",
    )
    p.add_argument(
        "--day-ahead",
        help="day-ahead price CSV for a --prices FILE (default: FILE itself, as for a "
        "day-ahead-priced series)",
    )
    p.add_argument("--days", type=int, default=30, help="days to replay (default 30)")
    p.add_argument("--broker", help="use this broker, mqtt://HOST:PORT (default: embedded)")
    p.add_argument("--summary", type=Path, default=Path("rtp-battery-demo/summary.json"))
    p.add_argument("--plot", type=Path, default=Path("rtp-battery-demo/replay.png"))
    p.add_argument("--model", type=Path, help="model bundle (default models/default)")
    p.add_argument("--seed", type=int, default=0, help="synthetic series seed")
    p.add_argument("--comed-base-url", default=COMED_API_URL)
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(func=_cmd_demo)


def _cmd_demo(args: argparse.Namespace) -> int:
    from simulator.demo import DEFAULT_MODEL, DemoOptions, run_demo

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.days < 1:
        raise ValueError("--days must be at least 1")
    result = run_demo(
        DemoOptions(
            prices=args.prices,
            days=args.days,
            broker=args.broker,
            summary=args.summary,
            plot=args.plot,
            model_dir=args.model or DEFAULT_MODEL,
            comed_base_url=args.comed_base_url,
            seed=args.seed,
            progress=not args.no_progress,
            day_ahead=args.day_ahead,
        )
    )
    return 0 if result.missed_hours == 0 else 1


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (also used to test --help)."""
    parser = argparse.ArgumentParser(
        prog="rtp-battery",
        description="Home-battery controller for ComEd Hourly Pricing: train and evaluate DQN "
        "policies against the perfect-foresight optimum and forecasting baselines, and fetch "
        "ComEd prices.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_train(sub)
    _add_evaluate(sub)
    _add_prices(sub)
    _add_controller(sub)
    _add_simulator(sub)
    _add_demo(sub)
    return parser


class UsageError(ValueError):
    """A command-line value that parses but cannot be used (argparse's own errors exit 2 too)."""


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the `rtp-battery` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (RtpBatteryError, ValueError, TimeoutError, ConnectionError) as error:
        print(f"rtp-battery: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
