"""The deviation model in a bundle: plain arrays in `deviation_model.npz`, never pickle.

The bundle's manifest records the file's sha256, the model's smoothing, transform and bucket
scheme, and what it was fitted on (bundle.DeviationModelManifest); `load_deviation_model`
checks the hash, opens the file with `allow_pickle=False`, and lets
`DeviationModel.from_arrays` refuse wrong shapes, non-finite numbers and rows that are not
probabilities — the safe loader's rules for every bundle file. Files saved before the bucket
scheme was recorded load as hour-of-day models.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from controller.core.deviation_model import DeviationModel
from controller.core.timestamps import format_iso_utc
from controller.errors import ModelBundleError
from controller.model.bundle import DeviationModelManifest, Manifest, sha256_file

__all__ = ["DEVIATION_FILE", "load_deviation_model", "save_deviation_model"]

DEVIATION_FILE = "deviation_model.npz"
MAX_FILE_BYTES = 1_000_000
"""The model is a few kilobytes; a larger file is not one."""


def save_deviation_model(
    bundle_dir: Path, model: DeviationModel, fitted_start_utc: int, fitted_end_utc: int
) -> DeviationModelManifest:
    """Write the model's arrays beside the policy; the manifest entry that describes them."""
    path = bundle_dir / DEVIATION_FILE
    buffer = io.BytesIO()
    arrays = model.as_arrays()
    np.savez(
        buffer,
        smoothing=arrays["smoothing"],
        transform_asinh=arrays["transform_asinh"],
        state_grid=arrays["state_grid"],
        bin_values_cents=arrays["bin_values_cents"],
        transitions=arrays["transitions"],
        buckets_day_ahead_tercile=arrays["buckets_day_ahead_tercile"],
        tercile_edges_cents=arrays["tercile_edges_cents"],
    )
    path.write_bytes(buffer.getvalue())
    return DeviationModelManifest(
        sha256=sha256_file(path),
        smoothing=model.smoothing,
        transform=model.transform,
        bucket_scheme=model.scheme,
        fitted_start_utc=format_iso_utc(fitted_start_utc),
        fitted_end_utc=format_iso_utc(fitted_end_utc),
    )


def load_deviation_model(bundle_dir: Path, manifest: Manifest) -> DeviationModel:
    """The bundle's model, checked (ModelBundleError on any problem, naming the file)."""
    entry = manifest.deviation_model
    if entry is None:
        raise ModelBundleError(f"bundle {manifest.name!r} has no deviation model")
    path = bundle_dir / entry.file
    if not path.is_file() or path.stat().st_size > MAX_FILE_BYTES:
        raise ModelBundleError(f"{path} is missing or too large for a deviation model")
    if sha256_file(path) != entry.sha256:
        raise ModelBundleError(
            f"{path} does not match the manifest's sha256; the file was changed — refit it"
        )
    try:
        with np.load(path, allow_pickle=False) as arrays:
            model = DeviationModel.from_arrays({name: arrays[name] for name in arrays.files})
    except (ValueError, KeyError, OSError, zipfile.BadZipFile) as error:
        raise ModelBundleError(f"{path} is not a deviation model: {error}") from None
    recorded = (entry.smoothing, entry.transform, entry.bucket_scheme)
    if (model.smoothing, model.transform, model.scheme) != recorded:
        raise ModelBundleError(f"{path} disagrees with its manifest entry")
    return model
