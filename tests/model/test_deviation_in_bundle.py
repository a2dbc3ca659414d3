"""A bundle's deviation model (controller/model/deviation.py): written as plain arrays, read
back equal, and refused — with a typed error naming the file — when tampered with, pickled,
or out of line with its manifest entry. Bundles without one still load their manifest."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

from controller.core.deviation_model import fit_deviation_model
from controller.errors import ModelBundleError
from controller.model.bundle import Manifest, read_manifest
from controller.model.deviation import DEVIATION_FILE, load_deviation_model, save_deviation_model
from simulator.shared_data import REPO_ROOT
from tests.intra_hour_market import START_UTC, spiky_market


def _bundle(tmp_path: Path) -> tuple[Path, Manifest]:
    model = fit_deviation_model(spiky_market(), 48, 96)
    entry = save_deviation_model(tmp_path, model, START_UTC, START_UTC + 48 * 3600)
    default = read_manifest(REPO_ROOT / "models" / "da5-fit")
    manifest = default.model_copy(update={"deviation_model": entry})
    (tmp_path / "manifest.json").write_text(manifest.dump())
    return tmp_path, read_manifest(tmp_path)


def test_the_model_round_trips_through_the_bundle(tmp_path: Path) -> None:
    bundle, manifest = _bundle(tmp_path)
    assert manifest.deviation_model is not None
    assert json.loads((bundle / "manifest.json").read_text())["deviation_model"]["smoothing"] == 0.8
    model = load_deviation_model(bundle, manifest)
    again = fit_deviation_model(spiky_market(), 48, 96)
    assert np.array_equal(model.transitions, again.transitions)


def test_old_bundles_have_no_model_and_say_so() -> None:
    manifest = read_manifest(REPO_ROOT / "models" / "da5-fit")
    assert manifest.deviation_model is None
    assert "deviation_model" not in json.loads(manifest.dump())
    with pytest.raises(ModelBundleError, match="has no deviation model"):
        load_deviation_model(REPO_ROOT / "models" / "da5-fit", manifest)


def test_a_changed_file_is_refused(tmp_path: Path) -> None:
    bundle, manifest = _bundle(tmp_path)
    path = bundle / DEVIATION_FILE
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte
    path.write_bytes(bytes(data))
    with pytest.raises(ModelBundleError, match="sha256"):
        load_deviation_model(bundle, manifest)


def test_a_pickled_array_is_refused_even_with_a_matching_hash(tmp_path: Path) -> None:
    bundle, manifest = _bundle(tmp_path)
    buffer = io.BytesIO()
    np.savez(buffer, transitions=np.array([object()], dtype=object))
    (bundle / DEVIATION_FILE).write_bytes(buffer.getvalue())
    from controller.model.bundle import sha256_file

    assert manifest.deviation_model is not None
    entry = manifest.deviation_model.model_copy(
        update={"sha256": sha256_file(bundle / DEVIATION_FILE)}
    )
    with pytest.raises(ModelBundleError, match="is not a deviation model"):
        load_deviation_model(bundle, manifest.model_copy(update={"deviation_model": entry}))


def test_a_tercile_model_round_trips_and_its_manifest_says_so(tmp_path: Path) -> None:
    model = fit_deviation_model(spiky_market(), 48, 96, scheme="day_ahead_tercile")
    entry = save_deviation_model(tmp_path, model, START_UTC, START_UTC + 48 * 3600)
    assert entry.bucket_scheme == "day_ahead_tercile"
    default = read_manifest(REPO_ROOT / "models" / "da5-fit")
    (tmp_path / "manifest.json").write_text(
        default.model_copy(update={"deviation_model": entry}).dump()
    )
    manifest = read_manifest(tmp_path)
    again = load_deviation_model(tmp_path, manifest)
    assert again.scheme == "day_ahead_tercile"
    assert np.array_equal(again.tercile_edges_cents, model.tercile_edges_cents)
    assert manifest.deviation_model is not None
    lying = manifest.deviation_model.model_copy(update={"bucket_scheme": "hour_of_day"})
    with pytest.raises(ModelBundleError, match="disagrees"):
        load_deviation_model(tmp_path, manifest.model_copy(update={"deviation_model": lying}))


def test_a_bundle_saved_before_the_scheme_was_recorded_loads_as_hour_of_day(
    tmp_path: Path,
) -> None:
    """Its npz has no scheme arrays and its manifest entry no `bucket_scheme`."""
    from controller.model.bundle import sha256_file

    model = fit_deviation_model(spiky_market(), 48, 96)
    arrays = model.as_arrays()
    buffer = io.BytesIO()
    np.savez(
        buffer,
        smoothing=arrays["smoothing"],
        transform_asinh=arrays["transform_asinh"],
        state_grid=arrays["state_grid"],
        bin_values_cents=arrays["bin_values_cents"],
        transitions=arrays["transitions"],
    )
    (tmp_path / DEVIATION_FILE).write_bytes(buffer.getvalue())
    old_entry = {
        "file": DEVIATION_FILE,
        "sha256": sha256_file(tmp_path / DEVIATION_FILE),
        "smoothing": model.smoothing,
        "transform": model.transform,
        "fitted_start_utc": "2024-06-03T05:00:00Z",
        "fitted_end_utc": "2024-06-05T05:00:00Z",
    }
    text = json.loads(read_manifest(REPO_ROOT / "models" / "da5-fit").dump())
    (tmp_path / "manifest.json").write_text(json.dumps(text | {"deviation_model": old_entry}))
    manifest = read_manifest(tmp_path)
    assert manifest.deviation_model is not None
    assert manifest.deviation_model.bucket_scheme == "hour_of_day"
    loaded = load_deviation_model(tmp_path, manifest)
    assert loaded.scheme == "hour_of_day"
    assert np.array_equal(loaded.transitions, model.transitions)
