"""Bad input, fuzzed: every outside input gives a typed error or a rejection — never a crash,
never a state change."""

from __future__ import annotations

import json
import shutil
import tempfile
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.adapters.comed.feed import parse_feed_body
from controller.core.battery import PAPER_BATTERY
from controller.core.prices import parse_price_csv
from controller.core.profiles import PROFILES
from controller.errors import ModelBundleError, PriceFeedMalformed, PriceFileError
from controller.model.bundle import check_compatible, read_manifest, verify_policy_file
from controller.settings import ConfigError, ControllerSettings, load_settings
from controller.wire.messages import PayloadError, parse_command, parse_state
from simulator.world.battery_device import BatteryDevice

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=12), children, max_size=6)
    ),
    max_leaves=20,
)
HOUR = datetime(2025, 6, 1, 17, tzinfo=UTC)
VALID_COMMAND: dict[str, Any] = {
    "schema": 1,
    "hour_start_utc": "2025-06-01T17:00:00Z",
    "action": "charge",
    "decision_id": "x:17",
    "issued_at_utc": "2025-06-01T17:02:00Z",
    "valid_until_utc": "2025-06-01T18:00:00Z",
    "reason": "policy",
    "model_id": "m",
}


def _mutations() -> st.SearchStrategy[bytes]:
    """Raw bytes, random JSON, and valid commands with one field replaced."""
    mutated = st.tuples(st.sampled_from(sorted(VALID_COMMAND)), json_values).map(
        lambda kv: json.dumps({**VALID_COMMAND, kv[0]: kv[1]}).encode()
    )
    return st.binary(max_size=300) | json_values.map(lambda v: json.dumps(v).encode()) | mutated


@settings(max_examples=300, deadline=None)
@given(payload=_mutations())
def test_random_command_payloads_are_rejected_without_state_change(payload: bytes) -> None:
    device = BatteryDevice(PAPER_BATTERY, None)
    before = (device.state.charge_kwh, list(device.state.applied_ids), device.state.mode)
    outcome = device.check(payload, HOUR, HOUR + timedelta(minutes=3))
    assert (device.state.charge_kwh, device.state.applied_ids, device.state.mode) == before
    if outcome.result == "applied":  # only a real, current command can pass
        command = parse_command(payload)
        assert command.hour_start_utc == HOUR and command.valid_until_utc > HOUR
    else:
        assert outcome.result.startswith("rejected_") and outcome.detail


@settings(max_examples=300, deadline=None)
@given(payload=st.binary(max_size=300) | json_values.map(lambda v: json.dumps(v).encode()))
def test_random_state_payloads_raise_only_payload_error(payload: bytes) -> None:
    try:
        state = parse_state(payload)
    except PayloadError:
        return
    assert 0 <= state.charge_kwh <= state.capacity_kwh + 1e-9


@settings(max_examples=300, deadline=None)
@given(body=st.text(max_size=300) | json_values.map(json.dumps))
def test_random_feed_bodies_raise_only_malformed(body: str) -> None:
    try:
        points = parse_feed_body(body)
    except PriceFeedMalformed:
        return
    assert points == sorted(points)


@settings(max_examples=300, deadline=None)
@given(
    rows=st.lists(st.lists(st.text(max_size=25), min_size=0, max_size=4), max_size=8),
    header=st.sampled_from(
        [
            "hour_start_utc,price_cents_per_kwh",
            "hour_start_utc,price_cents_per_kwh,n_intervals",
            "junk",
        ]
    ),
)
def test_random_price_files_raise_only_price_file_error(rows: list[list[str]], header: str) -> None:
    text = header + "\n" + "\n".join(",".join(r) for r in rows)
    try:
        series = parse_price_csv(text, "fuzz.csv")
    except PriceFileError as error:
        assert str(error).startswith("fuzz.csv")
        return
    assert len(series) >= 1


@pytest.fixture(scope="module")
def bundle_copy(smoke_bundle: Path) -> Path:
    root = Path(tempfile.mkdtemp())
    shutil.copytree(smoke_bundle, root / "b")
    return root / "b"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    key=st.sampled_from(
        [
            "schema",
            "name",
            "profile",
            "observation",
            "action_table",
            "battery",
            "training_series",
            "policy_sha256",
            "seed",
            "steps",
        ]
    ),
    value=json_values,
)
def test_corrupted_manifests_are_bundle_errors(bundle_copy: Path, key: str, value: Any) -> None:
    original = (bundle_copy / "manifest.json").read_text()
    manifest = json.loads(original)
    manifest[key] = value
    (bundle_copy / "manifest.json").write_text(json.dumps(manifest))
    try:
        loaded = read_manifest(bundle_copy)
        check_compatible(loaded, PROFILES["paper"], str(bundle_copy))
        verify_policy_file(bundle_copy, loaded)
    except ModelBundleError:
        pass
    finally:
        (bundle_copy / "manifest.json").write_text(original)


@settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(offset=st.integers(0, 140_000), junk=st.binary(min_size=1, max_size=64))
def test_corrupted_zips_are_bundle_errors(
    bundle_copy: Path, tmp_path_factory: pytest.TempPathFactory, offset: int, junk: bytes
) -> None:
    from controller.model.bundle import sha256_file
    from controller.model.loader import Sb3DqnPolicy

    work = tmp_path_factory.mktemp("zip")
    shutil.copytree(bundle_copy, work / "b")
    zip_path = work / "b" / "policy.zip"
    data = bytearray(zip_path.read_bytes())
    offset %= len(data)
    for k, byte in enumerate(junk[: len(data) - offset]):
        data[offset + k] ^= byte or 0xFF  # every touched byte really changes
    zip_path.write_bytes(bytes(data))
    with pytest.raises(ModelBundleError, match="sha256"):
        Sb3DqnPolicy.load(work / "b", PROFILES["paper"])
    manifest = json.loads((work / "b" / "manifest.json").read_text())
    manifest["policy_sha256"] = sha256_file(zip_path)  # now the loader itself must cope
    (work / "b" / "manifest.json").write_text(json.dumps(manifest))
    try:
        policy = Sb3DqnPolicy.load(work / "b", PROFILES["paper"])
    except ModelBundleError:
        return
    assert policy.decide(__import__("numpy").zeros(49, dtype="float32")).action in range(3)


SECTIONS = {
    name: sorted(getattr(field.annotation, "model_fields", {}))
    for name, field in ControllerSettings.model_fields.items()
}


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_random_config_values_are_config_errors(data: st.DataObject) -> None:
    section = data.draw(st.sampled_from(sorted(SECTIONS)))
    value = data.draw(json_values)
    fields = SECTIONS[section]
    overrides: dict[str, Any]
    if fields:
        overrides = {section: {data.draw(st.sampled_from([*fields, "bogus"])): value}}
    else:
        overrides = {section: value}
    try:
        load_settings(None, **overrides)
    except ConfigError as error:
        assert str(error).startswith("invalid configuration")
