"""The Grafana dashboard (deploy/grafana/) against the exporter and a real Prometheus.

Grafana is not installable here, so the dashboard has not been opened in Grafana (README). What
is checked instead: every metric its queries name is one the controller's exporter serves, and
every query is valid PromQL with data behind it, asked of Debian's `prometheus` scraping the
controller's own exporter (`ControllerMetrics.serve`, as the daemon serves it) on 127.0.0.1.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlencode
from urllib.request import urlopen

import pytest
from prometheus_client import generate_latest

from controller.adapters.prometheus.metrics import ControllerMetrics
from simulator.shared_data import REPO_ROOT
from simulator.world.embedded_broker import free_port
from tests.conftest import wait_until

DASHBOARD = REPO_ROOT / "deploy" / "grafana" / "dashboards" / "rtp-battery.json"
DATASOURCE = REPO_ROOT / "deploy" / "grafana" / "provisioning" / "datasources" / "prometheus.yaml"
METRIC = re.compile(r"\brtp_battery_[a-z0-9_]+")
SERIES_SUFFIXES = ("_bucket", "_count", "_sum", "_total", "_created", "_info")


def _queries() -> list[str]:
    dashboard = json.loads(DASHBOARD.read_text())
    return [t["expr"] for panel in dashboard["panels"] for t in panel["targets"]]


def _exporter(now: float) -> ControllerMetrics:
    """The daemon's exporter after an hour's work: a price, a decision, a battery state."""
    metrics = ControllerMetrics(time.time)
    metrics.model_loaded("m", "da5-fit", "da5-fit-v1")
    metrics.prices_updated(int(now) - 3600, 3.2, now - 400)
    metrics.battery_charge(6.5, now - 20)
    metrics.decision_made("charge", "policy", 0.02, now)
    metrics.decision_made("idle", "stale_prices", 0.01, now)
    metrics.mark_to_market(123.0)
    metrics.day_result(int(now) - 86_400, 40.0, 95.0)
    metrics.day_ahead_known(30)
    metrics.mqtt_state(True)
    return metrics


def test_every_metric_the_dashboard_queries_is_one_the_exporter_serves() -> None:
    served = {
        line.split("{")[0].split(" ")[0]
        for line in generate_latest(_exporter(time.time()).registry).decode().splitlines()
        if line and not line.startswith("#")
    }
    queries = _queries()
    assert len(queries) >= 9
    for expr in queries:
        for name in METRIC.findall(expr):
            assert name in served, f"{name} (in {expr!r}) is not served; served: {sorted(served)}"
    # the provisioned datasource is the one every panel names
    uid = re.search(r"uid:\s*(\S+)", DATASOURCE.read_text())
    dashboard = json.loads(DASHBOARD.read_text())
    assert uid is not None
    assert {p["datasource"]["uid"] for p in dashboard["panels"]} == {uid.group(1)}


@pytest.fixture
def prometheus(tmp_path: Path) -> Iterator[str]:
    """Debian's prometheus scraping the exporter every second; yields its base URL."""
    binary = shutil.which("prometheus")
    if binary is None:
        pytest.skip("prometheus not installed: apt-get install prometheus (.ci/run does)")
    _, exporter_port = _exporter(time.time()).serve("127.0.0.1", 0)
    config = tmp_path / "prometheus.yml"
    config.write_text(
        "global:\n  scrape_interval: 1s\n"
        "scrape_configs:\n  - job_name: rtp-battery\n"
        f"    static_configs:\n      - targets: ['127.0.0.1:{exporter_port}']\n"
    )
    port = free_port()
    log = (tmp_path / "prometheus.log").open("wb")
    process = subprocess.Popen(
        [
            binary,
            f"--config.file={config}",
            f"--storage.tsdb.path={tmp_path / 'tsdb'}",
            f"--web.listen-address=127.0.0.1:{port}",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    base = f"http://127.0.0.1:{port}"
    try:
        wait_until(lambda: _ready(base), 30, "prometheus ready")
        wait_until(lambda: _query(base, 'up{job="rtp-battery"} == 1')["result"], 30, "a scrape")
        yield base
    finally:
        process.terminate()
        process.wait(30)
        log.close()


def _ready(base: str) -> bool:
    try:
        with urlopen(f"{base}/-/ready", timeout=2) as response:
            return bool(response.status == 200)
    except OSError:
        return False


def _query(base: str, expr: str) -> dict[str, object]:
    """Prometheus's instant query; a PromQL error is a 400 with `errorType: bad_data`."""
    try:
        with urlopen(f"{base}/api/v1/query?{urlencode({'query': expr})}", timeout=10) as r:
            body = json.loads(r.read())
    except OSError as error:  # HTTPError is an OSError: read its JSON error
        body = json.loads(error.read()) if hasattr(error, "read") else {"error": str(error)}
    assert body.get("status") == "success", f"{expr!r}: {body.get('error')}"
    return dict(body["data"])


def test_every_dashboard_query_is_valid_promql_with_data_behind_it(prometheus: str) -> None:
    for expr in _queries():
        data = _query(prometheus, expr)
        if not any(op in expr for op in ("increase(", "rate(", "{reason!=", "{result!=")):
            # a plain gauge (or arithmetic on one) has a sample from the first scrape on
            assert data["result"], f"{expr!r}: no data"
