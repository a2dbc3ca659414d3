"""The daemon's signals as systemd sends them, on real parts (issue: shutdown and reload).

- SIGTERM while ComEd accepts connections but never answers: the daemon must exit 0 well
  inside systemd's `TimeoutStopSec=90` (here: 15 s), with `offline` published;
- SIGHUP reloads `policy.model_dir` (a symlink a retrain switches): a good bundle is swapped
  in, a broken one is refused and the old model keeps deciding;
- a metrics port already in use is one line, not a traceback.
"""

from __future__ import annotations

import json
import shutil
import signal
import socket
import time
from pathlib import Path

from controller.model.bundle import sha256_file
from controller.stores.bundles import BundleSlot
from simulator.shared_data import REPO_ROOT
from simulator.world.comed_api import ComedApiServer, Fault
from tests.conftest import (
    Broker,
    Subscriber,
    controller_config,
    free_port,
    metric_lines,
    run_cli,
    wait_until,
)

PREFIX = "rtp-battery/signals"
DEFAULT = REPO_ROOT / "models" / "da-hourly"


def _config(tmp_path: Path, broker: Broker, base_url: str, model: Path, metrics_port: int) -> Path:
    return controller_config(  # ComEd's defaults: 3 attempts × 20 s, backoff 2 s
        tmp_path / "controller.toml",
        site_id="signals",
        state_dir=tmp_path / "state",
        broker=broker,
        base_url=base_url,
        model_dir=model,
        metrics_port=metrics_port,
        schedule={"startup_wait_s": 1},
    )


def _hung_comed() -> ComedApiServer:
    """Accepts every connection and never answers (within the test)."""
    return ComedApiServer([], fault=lambda params: Fault(delay_s=120.0)).start()


def test_sigterm_with_a_hung_comed_exits_0_within_15_s_and_says_offline(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    api = _hung_comed()
    config = _config(tmp_path, mosquitto, api.base_url, DEFAULT, free_port())
    proc = run_cli("controller", "run", "--config", str(config))
    try:
        wait_until(lambda: len(api.requests) > 0, 60, "the first tick to ask ComEd")
        stopped = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(30)
        elapsed_s = time.monotonic() - stopped
    finally:
        if proc.poll() is None:
            proc.kill()
        api.stop()
    err = proc.stderr.read() if proc.stderr else ""
    assert code == 0, err
    assert elapsed_s < 15, f"stopping took {elapsed_s:.1f} s"
    wait_until(
        lambda: subscriber.last(f"{PREFIX}/controller/availability") == b"offline", 5, "offline"
    )


def _metric(port: int, name: str) -> str:
    return "\n".join(metric_lines(port, name))


def _renamed_copy(tmp_path: Path, name: str) -> Path:
    bundle = tmp_path / name
    shutil.copytree(DEFAULT, bundle)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["name"] = name
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    return bundle


def test_sighup_reloads_a_switched_bundle_and_keeps_the_old_one_when_the_new_is_bad(
    tmp_path: Path, mosquitto: Broker
) -> None:
    api = _hung_comed()
    first, second = _renamed_copy(tmp_path, "first"), _renamed_copy(tmp_path, "second")
    broken = _renamed_copy(tmp_path, "broken")
    (broken / "policy.zip").write_bytes(b"PK not a zip")
    manifest = json.loads((broken / "manifest.json").read_text())
    manifest["policy_sha256"] = sha256_file(broken / "policy.zip")
    (broken / "manifest.json").write_text(json.dumps(manifest))
    link = tmp_path / "current"
    link.symlink_to(first)
    port = free_port()
    proc = run_cli(
        "controller", "run", "--config", str(_config(tmp_path, mosquitto, api.base_url, link, port))
    )
    try:
        wait_until(lambda: _ready(port), 60, "metrics")
        assert 'model_id="first@' in _metric(port, "rtp_battery_model_info")
        _switch(link, second)
        proc.send_signal(signal.SIGHUP)
        wait_until(
            lambda: 'model_id="second@' in _metric(port, "rtp_battery_model_info"), 30, "reload"
        )
        _switch(link, broken)
        proc.send_signal(signal.SIGHUP)
        wait_until(
            lambda: 'result="failed"} 1.0' in _metric(port, "rtp_battery_model_reloads_total"),
            30,
            "the refused reload",
        )
        assert 'model_id="second@' in _metric(port, "rtp_battery_model_info")
        assert proc.poll() is None, "SIGHUP must not kill the daemon"
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        api.stop()
    err = proc.stderr.read() if proc.stderr else ""
    assert "reloaded model bundle" in err and "reload refused, keeping model second@" in err


def _ready(port: int) -> bool:
    try:
        return bool(_metric(port, "rtp_battery_model_info"))
    except OSError:  # nothing serves there yet
        return False


def _switch(link: Path, target: Path) -> None:
    """Repoint the symlink with a retrain's own promotion (stores/bundles.py)."""
    BundleSlot(link).promote(target)


def test_a_metrics_port_in_use_is_one_clear_line(tmp_path: Path, mosquitto: Broker) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        config = _config(tmp_path, mosquitto, "http://127.0.0.1:9/api", DEFAULT, port)
        proc = run_cli("controller", "run", "--config", str(config))
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2, err
    assert "Traceback" not in err and "already in use" in err


def test_a_second_daemon_and_decide_once_are_refused_naming_the_holder(
    tmp_path: Path, mosquitto: Broker, subscriber: Subscriber
) -> None:
    api = _hung_comed()
    config = _config(tmp_path, mosquitto, api.base_url, DEFAULT, free_port())
    first = run_cli("controller", "run", "--config", str(config))
    try:
        wait_until(lambda: len(api.requests) > 0, 60, "the first daemon to tick")
        second = run_cli("controller", "run", "--config", str(config))
        _, err = second.communicate(timeout=60)
        assert second.returncode == 2 and str(first.pid) in err, err
        once = run_cli("controller", "decide-once", "--config", str(config), "--charge-kwh", "1")
        _, err = once.communicate(timeout=60)
        assert once.returncode == 2 and str(first.pid) in err and "--dry-run" in err, err
        assert (tmp_path / "state" / "controller.pid").read_text().strip() == str(first.pid)
        assert first.poll() is None
    finally:
        first.send_signal(signal.SIGTERM)
        first.wait(30)
        api.stop()
    online = subscriber.messages.get(f"{PREFIX}/controller/availability", [])
    assert online.count(b"online") == 1, "only one daemon may announce itself"


def test_an_emptied_ledger_refuses_the_start_naming_the_file(
    tmp_path: Path, mosquitto: Broker
) -> None:
    ledger = tmp_path / "state" / "ledger.sqlite3"
    ledger.parent.mkdir()
    ledger.write_bytes(b"")
    config = _config(tmp_path, mosquitto, "http://127.0.0.1:9/api", DEFAULT, free_port())
    proc = run_cli("controller", "run", "--config", str(config))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and str(ledger) in err and "Traceback" not in err, err
    assert ledger.stat().st_size == 0, "the ledger must not be recreated silently"


def test_evaluate_takes_the_profile_from_the_bundle_as_the_daemon_does(
    tmp_path: Path, comed_rt_2024_csv: Path, comed_da_2024_csv: Path
) -> None:
    from controller.cli import main
    from controller.price_files import load_price_file, save_price_file

    series = load_price_file(comed_rt_2024_csv)
    day_ahead = load_price_file(comed_da_2024_csv)
    week = tmp_path / "week.csv"
    start = day_ahead.start_utc - 48 * 3600
    save_price_file(week, series.slice_utc(start, start + (48 + 24 * 7) * 3600))
    argv = ["evaluate", "--prices", str(week), "--day-ahead", str(comed_da_2024_csv)]
    assert main([*argv, "--models", str(DEFAULT), "--json", str(tmp_path / "r.json")]) == 0
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["profile"] == "da"
