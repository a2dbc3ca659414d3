"""The Grafana dashboard (deploy/grafana/) against the exporter and a real Prometheus.

Grafana is not installable here, so the dashboard has not been opened in Grafana
(docs/OWNERS.md). What is checked instead: every metric its queries name is one the
controller's or the Powerwall bridge's exporter serves, and every query is valid PromQL with
data behind it, asked of Debian's `prometheus` scraping both exporters
(`ControllerMetrics.serve` and `BridgeMetrics.serve`, as the daemon and the bridge serve them)
on 127.0.0.1.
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

from controller.adapters.prometheus.bridge_metrics import BridgeMetrics
from controller.adapters.prometheus.metrics import ControllerMetrics
from controller.core.owner_mode import OwnerMode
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
    """The daemon's exporter after an hour's work: a price, a decision, a battery state, and
    the owner's forced mode (an hour left) with a refused request."""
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
    metrics.owner_mode_set(OwnerMode("charge", now + 3600, now, 1), changed=True)
    metrics.owner_mode_refused("retained")
    metrics.home_power(1.5, 0.6, int(now) - 30)
    return metrics


def _bridge_exporter(now: float) -> BridgeMetrics:
    """The Powerwall bridge's exporter after a command, a poll and a failed one."""
    metrics = BridgeMetrics(time.time)
    metrics.command_handled("applied charge")
    metrics.command_handled("rejected: expired")
    metrics.gateway_failed("no_charge")
    metrics.charge_read(6.5)
    metrics.state_published(now - 10)
    metrics.connected.set(1)
    metrics.watch_forced(lambda: True)
    return metrics


def test_every_metric_the_dashboard_queries_is_one_an_exporter_serves() -> None:
    now = time.time()
    served = {
        line.split("{")[0].split(" ")[0]
        for registry in (_exporter(now).registry, _bridge_exporter(now).registry)
        for line in generate_latest(registry).decode().splitlines()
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
    """Debian's prometheus scraping both exporters every second; yields its base URL."""
    binary = shutil.which("prometheus")
    if binary is None:
        pytest.skip("prometheus not installed: apt-get install prometheus (.ci/run does)")
    controller_server, exporter_port = _exporter(time.time()).serve("127.0.0.1", 0)
    bridge_server, bridge_port = _bridge_exporter(time.time()).serve("127.0.0.1", 0)
    config = tmp_path / "prometheus.yml"
    config.write_text(
        "global:\n  scrape_interval: 1s\n"
        "scrape_configs:\n  - job_name: rtp-battery\n"
        "    static_configs:\n"
        f"      - targets: ['127.0.0.1:{exporter_port}', '127.0.0.1:{bridge_port}']\n"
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
        both_up = 'count(up{job="rtp-battery"} == 1) == 2'
        wait_until(lambda: _query(base, both_up)["result"], 30, "a scrape of both exporters")
        yield base
    finally:
        process.terminate()
        process.wait(30)
        log.close()
        for server in (controller_server, bridge_server):
            server.shutdown()
            server.server_close()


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
