"""Behind the meter, Home Assistant shows the home's power and the bill's savings: the status
carries the last 5-minute read (as mean kW) and the savings, and the home entities render
numbers from it — only for a home profile, and never from an old state."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import jinja2
import pytest

from controller.adapters.homeassistant.discovery import HOME_ENTITIES
from controller.app.status import StatusSources, controller_status
from controller.registry import home_assistant_discovery
from controller.stores.ledger import Ledger
from controller.stores.prices import PriceStore
from controller.wire.messages import BatteryState
from controller.wire.topics import Topics

NOW = datetime(2024, 7, 1, 17, 0, 30, tzinfo=UTC)
TOPICS = Topics("rtp-battery/home")


def _state(as_of: datetime) -> BatteryState:
    return BatteryState.model_validate(
        {
            "schema": 1,
            "charge_kwh": 6.0,
            "capacity_kwh": 13.5,
            "max_energy_per_hour_kwh": 5.0,
            "mode": "idle",
            "as_of_utc": as_of,
            "home_intervals": [
                {"interval_end_utc": "2024-07-01T16:55:00Z", "load_kwh": 0.2, "pv_kwh": 0.0},
                {"interval_end_utc": "2024-07-01T17:00:00Z", "load_kwh": 0.125, "pv_kwh": 0.05},
            ],
        }
    )


def _status(tmp_path: Path, home: bool, state: BatteryState) -> dict[str, object]:
    sources = StatusSources(
        PriceStore(tmp_path / "prices.sqlite3"),
        None,
        Ledger(tmp_path / "ledger.sqlite3"),
        None,
        13.5,
        900,
        home=home,
    )
    return controller_status(sources, None, state, NOW.timestamp())


def test_the_home_entities_render_the_last_read_and_the_savings(tmp_path: Path) -> None:
    status = json.loads(json.dumps(_status(tmp_path, True, _state(NOW))))
    assert status["home_load_kw"] == pytest.approx(1.5)  # 0.125 kWh in 5 minutes
    assert status["home_pv_kw"] == pytest.approx(0.6)
    assert status["home_interval_end_utc"] == "2024-07-01T17:00:00Z"
    assert status["savings_month_usd"] == status["profit_month_usd"]
    config = json.loads(home_assistant_discovery("home", TOPICS, home=True).payload)
    env = jinja2.Environment()
    for entity in HOME_ENTITIES:
        component = config["cmps"][entity.key]
        value = env.from_string(component["value_template"]).render(value_json=status)
        float(value)  # every home sensor gets a number
    plain = json.loads(home_assistant_discovery("home", TOPICS).payload)
    assert not {e.key for e in HOME_ENTITIES} & set(plain["cmps"])  # only behind the meter


def test_an_old_state_shows_no_load_and_an_arbitrage_profile_none_at_all(tmp_path: Path) -> None:
    old = _status(tmp_path, True, _state(datetime(2024, 7, 1, 16, 0, 0, tzinfo=UTC)))
    assert old["home_load_kw"] is None and old["home_pv_kw"] is None
    assert "home_load_kw" not in _status(tmp_path, False, _state(NOW))
