import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest

from controller.core import battery
from controller.core.actions import Action
from controller.core.battery import PAPER_BATTERY
from controller.wire.messages import BatteryCommand
from simulator.world.battery_device import BatteryDevice

HOUR = datetime(2025, 6, 1, 17, tzinfo=UTC)


def _command(**changes: object) -> bytes:
    fields: dict[str, object] = {
        "schema": 1,
        "hour_start_utc": HOUR,
        "action": "charge",
        "decision_id": "site:h17",
        "issued_at_utc": HOUR + timedelta(minutes=2),
        "valid_until_utc": HOUR + timedelta(hours=1),
        "reason": "policy",
        "model_id": "m",
    }
    fields.update(changes)
    return BatteryCommand.model_validate(fields).to_json()


NOW = HOUR + timedelta(minutes=3)


@pytest.mark.parametrize(
    "payload,result",
    [
        (b"{not json", "rejected_payload"),
        (_command().replace(b'"charge"', b'"boost"'), "rejected_payload"),
        (_command().replace(b'"schema":1', b'"schema":2'), "rejected_payload"),
        (_command()[:-1] + b',"extra":1}', "rejected_payload"),
        (_command(valid_until_utc=NOW - timedelta(seconds=1)), "rejected_expired"),
        (_command(hour_start_utc=HOUR - timedelta(hours=1)), "rejected_other_hour"),
    ],
)
def test_bad_commands_are_rejected_and_change_nothing(
    payload: bytes, result: str, tmp_path: Path
) -> None:
    device = BatteryDevice(PAPER_BATTERY, tmp_path)
    outcome = device.check(payload, HOUR, NOW)
    assert outcome.result == result and outcome.detail
    assert device.state.charge_kwh == 0 and device.state.applied_ids == []
    assert not (tmp_path / "battery_state.json").exists()


def test_a_decision_id_is_applied_once(tmp_path: Path) -> None:
    device = BatteryDevice(PAPER_BATTERY, tmp_path)
    first = device.check(_command(), HOUR, NOW)
    assert first.result == "applied" and first.command is not None
    device.accept(first.command)
    assert device.check(_command(), HOUR, NOW).result == "rejected_duplicate"


def test_steps_are_the_core_model_and_persist_across_restarts(tmp_path: Path) -> None:
    device = BatteryDevice(PAPER_BATTERY, tmp_path)
    outcome = device.check(_command(), HOUR, NOW)
    assert outcome.command is not None
    device.accept(outcome.command)
    result = device.step(Action.CHARGE)
    assert result == battery.step(PAPER_BATTERY, 0.0, Action.CHARGE)
    restarted = BatteryDevice(PAPER_BATTERY, tmp_path)
    assert restarted.state.charge_kwh == 5.0
    assert restarted.check(_command(), HOUR, NOW).result == "rejected_duplicate"


def test_fractional_steps_add_up_to_one_hour(tmp_path: Path) -> None:
    device = BatteryDevice(PAPER_BATTERY, None)
    for _ in range(60):
        device.step(Action.CHARGE, 1 / 60)
    assert math.isclose(device.state.charge_kwh, 5.0)
    assert math.isclose(device.energy_charged_kwh, 5.0)


def test_corrupt_state_file_is_a_clear_error(tmp_path: Path) -> None:
    (tmp_path / "battery_state.json").write_text(json.dumps({"charge_kwh": 99, "applied_ids": []}))
    with pytest.raises(ValueError, match="move it away"):
        BatteryDevice(PAPER_BATTERY, tmp_path)


@pytest.mark.parametrize(
    "slot_start,result",
    [
        (HOUR, "applied"),  # the slot 17:00–17:05 at 17:03
        (HOUR - timedelta(minutes=5), "rejected_other_hour"),  # a slot of the hour before
        (HOUR + timedelta(hours=1), "rejected_other_hour"),
    ],
)
def test_a_slot_command_is_checked_against_its_hour_and_its_own_validity(
    slot_start: datetime, result: str, tmp_path: Path
) -> None:
    device = BatteryDevice(PAPER_BATTERY, tmp_path)
    payload = _command(hour_start_utc=slot_start, valid_until_utc=slot_start + timedelta(minutes=5))
    assert device.check(payload, HOUR, NOW).result == result
    late = device.check(payload, HOUR, HOUR + timedelta(minutes=6))
    assert late.result in ("rejected_expired", "rejected_other_hour")
