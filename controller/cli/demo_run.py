"""`rtp-battery demo`: the whole live loop on one machine, in one command.

Starts an embedded broker (amqtt on 127.0.0.1, free port; `--broker` uses an existing one),
the replay (ComEd-compatible API + simulated clock + battery) and the real controller daemon
(clock = "mqtt") with the bundled model, replays a price series at full speed, then prints the
summary next to the baselines and the offline evaluation of the same model, and writes a PNG.

Prices: `comed:last-30d` (default) downloads the last days from ComEd through the real client
and cache, with ComEd's day-ahead prices of the same days (the bundled model observes them);
when ComEd is unreachable it says so and falls back to the seeded synthetic series and its
day-ahead twin (`synthetic`, see synthetic.py); or a price CSV (its own day-ahead prices, as
for a day-ahead-priced series, unless `--day-ahead` gives a file).
"""

from __future__ import annotations

import logging
import os
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import date, datetime, timedelta
from pathlib import Path
from urllib.parse import urlparse

from controller.adapters.comed.archive import (
    FetchOptions,
    fetch_day_ahead_to_csv,
    fetch_to_csv,
)
from controller.core.baselines import baseline_rollouts
from controller.core.prices import HourlyPriceSeries
from controller.core.profiles import get_profile
from controller.core.timestamps import CHICAGO
from controller.daemon import run as run_controller
from controller.errors import PriceFeedError
from controller.price_files import load_price_file, save_price_file
from controller.settings import COMED_API_URL, ControllerSettings, load_settings
from simulator.shared_data import REPO_ROOT
from simulator.world.replay import Replay, ReplayResult, replay_config, wait_for_controller
from simulator.world.synthetic import synthetic_day_ahead, synthetic_series

log = logging.getLogger(__name__)
DEFAULT_MODEL = REPO_ROOT / "models" / "default"
HISTORY_HOURS = 48


@dataclass
class DemoOptions:
    """Arguments of `rtp-battery demo`."""

    prices: str = "comed:last-30d"
    days: int = 30
    broker: str | None = None
    summary: Path = Path("rtp-battery-demo/summary.json")
    plot: Path = Path("rtp-battery-demo/replay.png")
    model_dir: Path = DEFAULT_MODEL
    comed_base_url: str = COMED_API_URL
    seed: int = 0
    progress: bool = True
    day_ahead: str | None = None


@dataclass(frozen=True)
class DemoPrices:
    """The series to replay, its day-ahead prices, and where they came from."""

    series: HourlyPriceSeries
    day_ahead: HourlyPriceSeries
    source: str


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "rtp-battery" / "comed"


def resolve_prices(options: DemoOptions, work: Path) -> DemoPrices:
    """The series to replay (history + days), its day-ahead prices, and their source."""
    hours = HISTORY_HOURS + options.days * 24
    if options.prices.startswith("comed:"):
        today = datetime.now(CHICAGO).date()
        first = today - timedelta(days=options.days + 3)
        fetch = FetchOptions(
            start_day=first.isoformat(),
            end_day=(today - timedelta(days=1)).isoformat(),
            out_dir=work,
            base_url=options.comed_base_url,
            cache_dir=_cache_dir(),
            read_timeout_s=10,
            progress=options.progress,
        )
        try:
            path = fetch_to_csv(fetch)
            series = load_price_file(path)
            if series.gaps():
                raise PriceFeedError(f"{len(series.gaps())} gap(s) in the downloaded prices")
            day_ahead = load_price_file(fetch_day_ahead_to_csv(fetch))
            return DemoPrices(
                series.slice_utc(series.end_utc - hours * 3600, None),
                day_ahead,
                f"ComEd real-time prices, {first} to {today - timedelta(days=1)}",
            )
        except PriceFeedError as error:
            print(
                f"ComEd is unreachable or incomplete ({error}); using the seeded synthetic "
                "ComEd-like series instead (simulator/world/synthetic.py)."
            )
            options = DemoOptions(**{**options.__dict__, "prices": "synthetic"})
    if options.prices == "synthetic":
        start = (
            int(datetime.combine(date(2025, 6, 1), datetime.min.time(), tzinfo=CHICAGO).timestamp())
            - HISTORY_HOURS * 3600
        )
        return DemoPrices(
            synthetic_series(start, hours, seed=options.seed),
            synthetic_day_ahead(start, hours),
            f"synthetic ComEd-like prices (seed {options.seed})",
        )
    series = load_price_file(options.prices)
    series = series.slice_utc(None, series.hour_start_utc(min(len(series), hours)))
    day_ahead = load_price_file(options.day_ahead) if options.day_ahead else series
    return DemoPrices(series, day_ahead, options.prices)


def _broker_address(options: DemoOptions) -> tuple[str, int, object | None]:
    if options.broker:
        url = urlparse(options.broker)
        if url.scheme != "mqtt" or not url.hostname:
            raise ValueError(f"--broker {options.broker!r}: expected mqtt://HOST:PORT")
        return url.hostname, url.port or 1883, None
    from simulator.world.embedded_broker import EmbeddedBroker, free_port

    port = free_port()
    return "127.0.0.1", port, EmbeddedBroker(port).start()


def _baselines(prices: DemoPrices, profile_name: str) -> dict[str, float]:
    profile = get_profile(profile_name)
    found = baseline_rollouts(profile.battery, prices.series, prices.day_ahead, HISTORY_HOURS)
    return {name: result.profit_usd for name, result in found.items()}


def _offline_profit(
    series_path: Path, day_ahead_path: Path, model_dir: Path, profile_name: str
) -> float:
    from simulator.evaluation.evaluate import evaluate, load_models

    profile = get_profile(profile_name)
    models = load_models([model_dir], profile)
    report = evaluate([series_path], models, profile, [day_ahead_path])
    return next(e.profit_usd for e in report.series[0].entries if e.kind == "model")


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


def run_demo(options: DemoOptions) -> ReplayResult:
    """Run everything; print the summary; write summary JSON and the PNG."""
    from simulator.evaluation import plots

    with tempfile.TemporaryDirectory(prefix="rtp-battery-demo-") as scratch:
        work = Path(scratch)
        prices = resolve_prices(options, work)
        series, source = prices.series, prices.source
        series_path = work / "replay_prices.csv"
        save_price_file(series_path, series)
        day_ahead_path = work / "replay_day_ahead.csv"
        save_price_file(day_ahead_path, prices.day_ahead)
        host, port, embedded = _broker_address(options)
        from simulator.world.embedded_broker import free_port

        api_port = free_port()
        settings = _demo_settings(options, work, (host, port), api_port)
        profile = get_profile(settings.policy.resolved_profile())
        replay = Replay(
            replay_config(
                settings,
                series,
                HISTORY_HOURS,
                len(series),
                options.summary.with_name("ledger.csv"),
                summary_path=options.summary,
                http_port=api_port,
                progress=options.progress,
                day_ahead=prices.day_ahead,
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
        offline_usd = _offline_profit(series_path, day_ahead_path, options.model_dir, profile.name)
        baselines = _baselines(prices, profile.name)
        _print_summary(result, source, baselines, offline_usd, time.monotonic() - started)
        plots.replay_plot(series, result.ledger_rows, options.plot, title=f"Demo replay: {source}")
        print(
            f"wrote {options.summary}, {options.summary.with_name('ledger.csv')} and {options.plot}"
        )
        return result


def _print_summary(
    result: ReplayResult,
    source: str,
    baselines: dict[str, float],
    offline_usd: float,
    wall_s: float,
) -> None:
    def pct(usd: float) -> str:
        return f"{100 * usd / result.optimum_usd:6.1f} %" if result.optimum_usd else "   n/a"

    print(
        f"\nReplayed {result.hours} hours of {source} in {wall_s:.1f} s "
        f"({result.missed_hours} missed)."
    )
    rows = [
        ("perfect-foresight optimum", result.optimum_usd),
        ("controller (live loop, this replay)", result.profit_usd),
        ("same model, offline evaluation", offline_usd),
        *((f"baseline: {name}", usd) for name, usd in baselines.items()),
    ]
    width = max(len(name) for name, _ in rows)
    for name, usd in rows:
        print(f"  {name.ljust(width)}  ${usd:8.2f}  {pct(usd)}")
    same = round(result.profit_usd, 2) == round(offline_usd, 2)
    print(f"  live == offline to the cent: {'yes' if same else 'NO'}")
