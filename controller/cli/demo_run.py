"""`rtp-battery demo`: the whole live loop on one machine, in one command.

Starts an embedded broker (amqtt on 127.0.0.1, free port; `--broker` uses an existing one),
the replay (ComEd-compatible API + simulated clock + battery) and the real controller daemon
(clock = "mqtt") with the bundled model, replays a price series at full speed, then prints the
summary next to the baselines and the offline evaluation of the same model, and writes a PNG.

Prices (demo_prices.py): `comed:last-30d` (default) downloads the last days from ComEd through
the real client and cache, with ComEd's day-ahead prices of the same days (the bundled model
observes them); when ComEd is unreachable it says so and falls back to the seeded synthetic
series and its day-ahead twin (`synthetic`, see synthetic.py); or a price CSV.

The bundled model decides every 5-minute slot (`da5-fit`): the demo then replays 5-minute
prints in 5-minute lockstep, scores the same model offline with `evaluate_slots` (with the
slot baselines and the slot battery's perfect foresight), and adds a day plot of the spikiest
day's prints and actions. An hourly bundle (`--model models/da-hourly`) replays hours.
"""

from __future__ import annotations

import dataclasses
import logging
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

from controller.cli.demo_prices import (
    HISTORY_HOURS,
    DemoOptions,
    DemoPrices,
    resolve_prices,
)
from controller.core.baselines import baseline_rollouts
from controller.core.profiles import Profile, get_profile, require_live
from controller.daemon import run as run_controller
from controller.price_files import save_price_file, save_print_file
from controller.settings import ControllerSettings, load_settings
from simulator.world.replay import Replay, ReplayResult, replay_config, wait_for_controller

__all__ = ["missed_steps", "run_demo"]

log = logging.getLogger(__name__)


def _broker_address(options: DemoOptions) -> tuple[str, int, object | None]:
    if options.broker:
        url = urlparse(options.broker)
        if url.scheme != "mqtt" or not url.hostname:
            raise ValueError(f"--broker {options.broker!r}: expected mqtt://HOST:PORT")
        return url.hostname, url.port or 1883, None
    from simulator.world.embedded_broker import EmbeddedBroker, free_port

    port = free_port()
    return "127.0.0.1", port, EmbeddedBroker(port).start()


@dataclass
class OfflineScore:
    """The same model and the baselines, offline on the replayed prices."""

    model_usd: float
    baselines_usd: dict[str, float] = field(default_factory=dict)


def _score_hours(
    prices: DemoPrices, paths: tuple[Path, Path], model_dir: Path, profile: Profile
) -> OfflineScore:
    from simulator.evaluation.evaluate import evaluate, load_models

    found = baseline_rollouts(profile.battery, prices.series, prices.day_ahead, HISTORY_HOURS)
    report = evaluate([paths[0]], load_models([model_dir], profile), profile, [paths[1]])
    model_usd = next(e.profit_usd for e in report.series[0].entries if e.kind == "model")
    return OfflineScore(model_usd, {name: r.profit_usd for name, r in found.items()})


def _score_slots(
    prices: DemoPrices, paths: tuple[Path, Path], model_dir: Path, profile: Profile, day_plot: Path
) -> OfflineScore:
    """`evaluate_slots` on the replayed prints (its baselines are the slot ones), and the
    spikiest day's plot of the model's and the hourly planner's slot actions."""
    from controller.core.intra_hour import IntraHourMarket, slot_rollout
    from controller.core.nowcast import hourly_day_ahead_mpc
    from controller.price_files import load_price_file, load_print_file
    from simulator.evaluation import intra_hour_plot
    from simulator.evaluation.evaluate import load_models
    from simulator.evaluation.evaluate_slots import evaluate_slots

    report = evaluate_slots([paths[0]], load_models([model_dir], profile), profile, [paths[1]])
    entries = report.series[0].entries
    market = IntraHourMarket.over_day_ahead(load_print_file(paths[0]), load_price_file(paths[1]))
    market = dataclasses.replace(market, name=prices.source)  # the day plot's title
    rollouts = {
        "model (offline)": next(iter(report.slot_rollouts.values())),
        "day_ahead_mpc (hourly)": slot_rollout(
            market, profile.battery, hourly_day_ahead_mpc(profile.battery, market), HISTORY_HOURS
        ),
    }
    day = intra_hour_plot.spikiest_day(market, HISTORY_HOURS, market.hours)
    intra_hour_plot.day_plot(market, rollouts, day, day_plot, min(24, market.hours - day))
    return OfflineScore(
        next(e.profit_usd for e in entries if e.kind == "model"),
        {e.name: e.profit_usd for e in entries if e.kind == "baseline"},
    )


def _demo_settings(
    options: DemoOptions, work: Path, broker: tuple[str, int], api_port: int
) -> ControllerSettings:
    """The controller's settings for a lockstep replay on this machine."""
    host, port = broker
    return load_settings(
        None,
        site_id="demo",
        state_dir=work / "controller",
        clock="mqtt",
        mqtt={"host": host, "port": port},
        comed={"base_url": f"http://127.0.0.1:{api_port}/api", "backoff_s": 0},
        policy={"model_dir": str(options.model_dir)},
        metrics={"enabled": False},
        log_level="WARNING",
    )


def _demo_profile(name: str) -> Profile:
    """The bundle's profile, refused before any work when the demo cannot replay it."""
    profile = get_profile(name)
    require_live(profile, "the demo")
    if profile.home is not None:
        raise ValueError(
            f"the demo replays a battery with nothing behind the meter; {profile.name} "
            "lives in a home: run `rtp-battery simulator replay --load FILE` with it "
            "(docs/HOME.md, Running it live)"
        )
    return profile


def run_demo(options: DemoOptions) -> ReplayResult:
    """Run everything; print the summary; write summary JSON and the PNG(s)."""
    from simulator.evaluation import plots

    with tempfile.TemporaryDirectory(prefix="rtp-battery-demo-") as scratch:
        work = Path(scratch)
        host, port, embedded = _broker_address(options)
        from simulator.world.embedded_broker import free_port

        api_port = free_port()
        settings = _demo_settings(options, work, (host, port), api_port)
        profile = _demo_profile(settings.policy.resolved_profile())
        slots = profile.cadence.decides_inside_the_hour
        prices = resolve_prices(options, work, slots)
        paths = _save_prices(prices, work)
        # the replay's ledger keeps rows it finds (a restarted replay resumes); a demo's is its
        # own run's, or a rerun on other days would count and plot the last run's hours too
        options.summary.with_name("ledger.csv").unlink(missing_ok=True)
        replay = Replay(
            replay_config(
                settings,
                prices.series,
                HISTORY_HOURS,
                len(prices.series),
                options.summary.with_name("ledger.csv"),
                summary_path=options.summary,
                http_port=api_port,
                progress=options.progress,
                day_ahead=prices.day_ahead,
                prints=prices.prints,
            )
        )
        stop = threading.Event()
        controller = threading.Thread(
            target=run_controller, args=(settings, stop), name="controller", daemon=True
        )
        started = time.monotonic()
        try:
            replay.start()
            controller.start()
            wait_for_controller(replay, 120)
            result = replay.run()
        finally:
            stop.set()
            controller.join(30)
            replay.stop()
            if embedded is not None:
                embedded.stop()  # type: ignore[attr-defined]
        wall_s = time.monotonic() - started
        written = [options.summary, options.summary.with_name("ledger.csv"), options.plot]
        if slots:
            written.append(options.plot.with_name(options.plot.stem + "_day.png"))
            score = _score_slots(prices, paths, options.model_dir, profile, written[-1])
        else:
            score = _score_hours(prices, paths, options.model_dir, profile)
        _print_summary(result, prices.source, score, wall_s)
        title = f"Demo replay: {prices.source}"
        plots.replay_plot(prices.series, result.ledger_rows, options.plot, title=title)
        print("wrote " + ", ".join(map(str, written)))
        return result


def _save_prices(prices: DemoPrices, work: Path) -> tuple[Path, Path]:
    """The replayed prices (5-minute when there are prints) and day-ahead prices as files,
    for the offline evaluation."""
    path = work / "replay_prices.csv"
    if prices.prints is not None:
        save_print_file(path, prices.prints)
    else:
        save_price_file(path, prices.series)
    day_ahead_path = work / "replay_day_ahead.csv"
    save_price_file(day_ahead_path, prices.day_ahead)
    return path, day_ahead_path


def _print_summary(result: ReplayResult, source: str, score: OfflineScore, wall_s: float) -> None:
    def pct(usd: float) -> str:
        return f"{100 * usd / result.optimum_usd:6.1f} %" if result.optimum_usd else "   n/a"

    steps = f"{result.hours} hours"
    if result.slots is not None:
        steps = f"{result.slots} 5-minute slots ({result.hours} hours)"
    print(f"\nReplayed {steps} of {source} in {wall_s:.1f} s ({missed_steps(result)} missed).")
    rows = [
        ("perfect-foresight optimum", result.optimum_usd),
        ("controller (live loop, this replay)", result.profit_usd),
        ("same model, offline evaluation", score.model_usd),
        *((f"baseline: {name}", usd) for name, usd in score.baselines_usd.items()),
    ]
    width = max(len(name) for name, _ in rows)
    for name, usd in rows:
        print(f"  {name.ljust(width)}  ${usd:8.2f}  {pct(usd)}")
    same = round(result.profit_usd, 2) == round(score.model_usd, 2)
    print(f"  live == offline to the cent: {'yes' if same else 'NO'}")


def missed_steps(result: ReplayResult) -> int:
    """Missed slots of a 5-minute replay, else missed hours."""
    return result.missed_slots if result.missed_slots is not None else result.missed_hours
