"""The owner's mode on the system-clock daemon, as it runs in a house (issue 13, part 2).

Real mosquitto, the real daemon on the UTC cron with `models/da-hourly`, the wall-clock
simulated battery and a ComEd stand-in at the real now. The owner (a test MQTT client, as Home
Assistant's select would) changes the mode; each change must take effect at once with a new
`owner_override` decision that the battery applies, survive a restart, expire by itself, and
leave the policy's first decision of the hour as it was. Bad and retained requests change
nothing and are counted. Waits are for real events (a message), each with a deadline.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import time
import tomllib
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt
import pytest
from paho.mqtt.enums import CallbackAPIVersion

from controller.core.timestamps import format_iso_utc
from simulator.faults.mosquitto_process import MosquittoBroker
from simulator.faults.system_clock import (
    PREFIX,
    Holdable,
    Watcher,
    spawn,
    stand_in,
    stop_process,
    write_config,
)
from simulator.shared_data import REPO_ROOT
from tests.conftest import metric_lines

pytestmark = pytest.mark.skipif(
    shutil.which("mosquitto") is None,
    reason="mosquitto not installed: apt-get install mosquitto (.ci/run does)",
)
MODE_SET = f"{PREFIX}/controller/mode/set"


def _owner_decisions(watcher: Watcher) -> list[dict[str, Any]]:
    """The distinct owner's decisions seen (no lock: `Watcher.wait` holds it already)."""
    decisions = list(watcher.decisions)
    seen = {d["decision_id"]: d for d in decisions if d["reason"] == "owner_override"}
    return list(seen.values())


def _request(broker: MosquittoBroker, payload: str, *, retain: bool = False) -> None:
    """Publish as the owner would (Home Assistant's select: the bare option, not retained)."""
    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id="owner")
    client.connect(broker.host, broker.port)
    client.loop_start()
    client.publish(MODE_SET, payload, qos=1, retain=retain).wait_for_publish(5)
    client.disconnect()
    client.loop_stop()


def _await_owner(watcher: Watcher, count: int, what: str) -> dict[str, Any]:
    watcher.wait(lambda w: len(_owner_decisions(w)) >= count, 30, what)
    return _owner_decisions(watcher)[count - 1]


def _metric(config: Path, line_start: str) -> float:
    port = tomllib.loads(config.read_text())["metrics"]["port"]
    (line,) = metric_lines(port, line_start)
    return float(line.split()[-1])


def _requests_take_effect_at_once(broker: MosquittoBroker, watcher: Watcher, config: Path) -> None:
    policy = next(d for d in watcher.decisions if d["reason"] == "policy")
    _request(broker, "charge")  # Home Assistant's select sends the bare option
    charge = _await_owner(watcher, 1, "the owner's charge")
    assert charge["action"] == "charge" and charge["decision_id"] != policy["decision_id"]
    watcher.wait(lambda w: charge["decision_id"] in w.applied, 30, "the battery charging")
    watcher.wait(lambda w: w.modes and w.modes[-1]["mode"] == "charge", 10, "mode shown")

    _request(broker, "turbo")  # a bad request changes nothing
    _request(broker, '{"mode": "idle"}')
    idle = _await_owner(watcher, 2, "the owner's idle")
    assert idle["action"] == "idle"
    assert _metric(config, 'rtp_battery_owner_mode_rejected_total{kind="payload"}') == 1
    assert _metric(config, 'rtp_battery_owner_mode{mode="idle"}') == 1


def _refused_retained(config: Path) -> bool:
    return _metric(config, 'rtp_battery_owner_mode_rejected_total{kind="retained"}') == 1


def _expiry_hands_back(broker: MosquittoBroker, watcher: Watcher) -> dict[str, Any]:
    until_iso = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(time.time() + 4))
    count = len(_owner_decisions(watcher))
    _request(broker, json.dumps({"mode": "discharge", "until_utc": until_iso}))
    assert _await_owner(watcher, count + 1, "the owner's discharge")["action"] == "discharge"
    resumed = _await_owner(watcher, count + 2, "the expiry back to the policy")
    assert "auto" in resumed["detail"]
    watcher.wait(lambda w: w.modes[-1]["mode"] == "auto", 10, "auto shown")
    return resumed


def test_the_owners_mode_takes_effect_at_once_survives_a_restart_and_expires(
    tmp_path: Path,
) -> None:
    api = stand_in(time.time(), Holdable())
    broker = MosquittoBroker.start_in(tmp_path / "broker", persistence=True)
    watcher = Watcher(broker)
    config = write_config(tmp_path, broker, api, REPO_ROOT / "models" / "da-hourly")
    battery_args = ["simulator", "battery", "--config", str(config)]
    battery_args += ["--state-dir", str(tmp_path / "bat"), "--metrics-port", "0"]
    battery = spawn(battery_args, tmp_path / "battery.log")
    run = ["controller", "run", "--config", str(config)]
    controller = spawn(run, tmp_path / "controller.log")
    try:
        watcher.wait(lambda w: any(d["reason"] == "policy" for d in w.decisions), 90, "policy")
        policy = next(d for d in watcher.decisions if d["reason"] == "policy")
        _requests_take_effect_at_once(broker, watcher, config)
        stop_process(controller)
        shown = len(watcher.modes)
        # a retained request would be replayed on every (re)subscribe: refused, not applied
        _request(broker, "discharge", retain=True)
        controller = spawn(run, tmp_path / "controller.log")  # the mode survives a restart
        watcher.wait(lambda w: len(w.modes) > shown, 60, "the restarted daemon's mode")
        assert watcher.modes[-1]["mode"] == "idle"
        assert watcher.modes[-1]["revision"] == watcher.modes[shown - 1]["revision"]
        watcher.wait(lambda w: _refused_retained(config), 10, "the retained request refused")
        _request(broker, "", retain=True)  # the owner clears it (not a request: ignored)
        resumed = _expiry_hands_back(broker, watcher)
    finally:
        stop_process(controller)
        stop_process(battery)
        watcher.stop()
        broker.stop()
        api.stop()
    ledger = sqlite3.connect(tmp_path / "state" / "ledger.sqlite3")
    (first,) = ledger.execute(
        "SELECT action, model_id, CAST(decided_at_utc AS INTEGER) FROM decisions "
        "WHERE decision_id = ?",
        (policy["decision_id"],),
    ).fetchall()  # the policy's row is untouched: first decision wins
    decided_at = format_iso_utc(first[2])
    assert (first[0], first[1], decided_at) == (
        policy["action"], policy["model_id"], policy["decided_at_utc"]
    )  # fmt: skip
    actions = [r[0] for r in ledger.execute("SELECT action FROM owner_decisions ORDER BY rowid")]
    (policy_then,) = ledger.execute(  # the expiry hands the rest of the step to the policy
        "SELECT action FROM decisions WHERE slot_start_utc = CAST(strftime('%s', ?) AS INTEGER)",
        (resumed["hour_start_utc"].replace("Z", ""),),
    ).fetchone()
    ledger.close()
    assert first and actions[:2] == ["charge", "idle"] and "discharge" in actions
    assert resumed["action"] == policy_then
