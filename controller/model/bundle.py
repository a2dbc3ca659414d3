"""Model bundle format: `models/<name>/{policy.zip, manifest.json, training_curve.csv}`.

The manifest is what lets the daemon refuse a model it cannot serve correctly: it records the
profile, observation spec, action table and battery spec the policy was trained with, the
training series and its sha256, hyperparameters, seed, steps, evaluation results, library
versions, the Q-network's kind and layer sizes, and the sha256 of `policy.zip`.

Loading never unpickles objects: the sha256 only detects accidents (anyone who can change the
zip can recompute it), so the network is built from the manifest's `network` entry — a kind
from an allow-list of this project's own classes — and only the weights (`policy.pth`, tensors
read with `torch.load(weights_only=True)`) come from the zip. Bundles written before `network`
existed get it from their profile and hyperparameters (`resolved_network`). See
models/README.md.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from controller.core.actions import ACTION_TABLE
from controller.core.profiles import Profile
from controller.errors import ModelBundleError

__all__ = [
    "CURVE_FILE",
    "MANIFEST_FILE",
    "POLICY_FILE",
    "DeviationModelManifest",
    "Manifest",
    "NetworkManifest",
    "check_compatible",
    "network_for",
    "read_manifest",
    "sha256_file",
    "verify_policy_file",
    "write_manifest",
]

MANIFEST_SCHEMA = 1
POLICY_FILE = "policy.zip"
MANIFEST_FILE = "manifest.json"
CURVE_FILE = "training_curve.csv"


class ObservationManifest(BaseModel):
    """Observation spec as recorded at training time."""

    model_config = ConfigDict(extra="forbid")
    version: str
    length: int
    features: list[str]


NetworkKind = Literal["mlp_q", "plan_hint_q"]
"""The allow-list: SB3's plain MLP Q-network, or the plan-hint network
(adapters/policy/plan_hint.py)."""
DEFAULT_NET_ARCH = (64, 64)


class DeviationModelManifest(BaseModel):
    """The bundle's deviation model (controller/model/deviation.py): its plain-array file, the
    file's sha256 and what it was fitted on."""

    model_config = ConfigDict(extra="forbid")
    file: Literal["deviation_model.npz"] = "deviation_model.npz"
    sha256: str = Field(pattern=r"^[0-9a-f]{64}$")
    smoothing: float = Field(ge=0.0, lt=1.0)
    transform: Literal["asinh", "identity"]
    bucket_scheme: Literal["hour_of_day", "day_ahead_tercile"] = "hour_of_day"
    """Which buckets the chain is counted in (core/deviation_buckets.py); manifests written
    before the scheme was recorded have none and are hour-of-day models."""
    fitted_start_utc: str
    fitted_end_utc: str


class NetworkManifest(BaseModel):
    """Which of the project's own Q-network classes to build, and its hidden layer sizes."""

    model_config = ConfigDict(extra="forbid")
    kind: NetworkKind
    net_arch: list[Annotated[int, Field(ge=1, le=4096)]] = Field(min_length=1, max_length=8)
    activation: Literal["relu"] = "relu"


def network_for(profile: Profile, net_arch: Sequence[int] = DEFAULT_NET_ARCH) -> NetworkManifest:
    """The network a trainer builds for a profile: plan-hint profiles get the hint network."""
    kind: NetworkKind = "plan_hint_q" if profile.observation.hint != "none" else "mlp_q"
    return NetworkManifest(kind=kind, net_arch=list(net_arch))


class TrainingSeriesManifest(BaseModel):
    """Which prices the policy was trained on."""

    model_config = ConfigDict(extra="forbid")
    name: str
    sha256: str
    start_utc: str
    end_utc: str
    hours: int


class Manifest(BaseModel):
    """manifest.json, validated strictly: unknown keys are an error."""

    model_config = ConfigDict(extra="forbid")
    schema_version: int = Field(alias="schema")
    name: str
    profile: str
    algorithm: str
    observation: ObservationManifest
    action_table: dict[str, str]
    battery: dict[str, float]
    training_series: TrainingSeriesManifest
    hyperparameters: dict[str, Any]
    seed: int
    steps: int
    evaluation: dict[str, Any]
    library_versions: dict[str, str]
    created_utc: str
    policy_sha256: str
    network: NetworkManifest | None = None
    deviation_model: DeviationModelManifest | None = None
    """Set for bundles that plan on a deviation model (`sdp_mpc`); older bundles have none."""

    def resolved_network(self, profile: Profile) -> NetworkManifest:
        """The recorded network, or (bundles from before it was recorded) the profile's."""
        if self.network is not None:
            return self.network
        net_arch = self.hyperparameters.get("net_arch", list(DEFAULT_NET_ARCH))
        try:
            return network_for(profile, net_arch)
        except (ValidationError, TypeError) as error:
            raise ModelBundleError(
                f"bundle {self.name!r}: hyperparameters.net_arch {net_arch!r} is not a list of "
                f"layer sizes ({error})"
            ) from None

    def dump(self) -> str:
        """JSON text with the wire name `schema` (no `network` key when it is not set)."""
        skip = {key for key in ("network", "deviation_model") if getattr(self, key) is None}
        return json.dumps(self.model_dump(by_alias=True, exclude=skip or None), indent=2) + "\n"


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 16), b""):
            digest.update(block)
    return digest.hexdigest()


def read_manifest(bundle_dir: Path) -> Manifest:
    """Load and validate manifest.json (ModelBundleError on any problem)."""
    path = bundle_dir / MANIFEST_FILE
    try:
        manifest = Manifest.model_validate_json(path.read_bytes())
    except FileNotFoundError:
        raise ModelBundleError(
            f"{path} not found; a bundle is a directory with {POLICY_FILE} and {MANIFEST_FILE}"
        ) from None
    except ValidationError as error:
        raise ModelBundleError(f"{path} is not a valid manifest: {error}") from None
    if manifest.schema_version != MANIFEST_SCHEMA:
        raise ModelBundleError(
            f"{path}: manifest schema {manifest.schema_version} is not "
            f"supported (expected {MANIFEST_SCHEMA})"
        )
    return manifest


def check_compatible(manifest: Manifest, profile: Profile, where: str) -> None:
    """Refuse a bundle trained for another observation, action table or battery."""
    expected_obs = profile.observation_dict()
    problems = []
    if manifest.observation.model_dump() != expected_obs:
        problems.append(
            f"observation spec {manifest.observation.version!r} (length "
            f"{manifest.observation.length}) != {expected_obs['version']!r} (length "
            f"{expected_obs['length']})"
        )
    if manifest.action_table != {str(k): v for k, v in ACTION_TABLE.items()}:
        problems.append(f"action table {manifest.action_table} != {ACTION_TABLE}")
    if manifest.battery != profile.battery.as_dict():
        problems.append(
            f"battery {manifest.battery} != profile {profile.name!r} {profile.battery.as_dict()}"
        )
    if problems:
        raise ModelBundleError(
            f"{where} does not match profile {profile.name!r}: "
            + "; ".join(problems)
            + ". Retrain with `rtp-battery train` "
            "for this profile or choose the matching profile."
        )


def verify_policy_file(bundle_dir: Path, manifest: Manifest) -> Path:
    """Path of policy.zip after checking its sha256 against the manifest."""
    path = bundle_dir / POLICY_FILE
    if not path.is_file():
        raise ModelBundleError(f"{path} not found")
    actual = sha256_file(path)
    if actual != manifest.policy_sha256:
        raise ModelBundleError(
            f"{path} sha256 {actual[:12]}… does not match the manifest "
            f"({manifest.policy_sha256[:12]}…); the file was changed or "
            "corrupted — restore it or retrain"
        )
    return path


def library_versions() -> dict[str, str]:
    """Versions recorded in manifests (a bundle is only trusted with the libraries it met)."""
    import gymnasium
    import numpy
    import stable_baselines3
    import torch

    import controller

    return {
        "rtp_battery": controller.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": numpy.__version__,
    }


def write_manifest(
    out: Path,
    *,
    name: str,
    profile: Profile,
    training_series: dict[str, Any],
    hyperparameters: dict[str, Any],
    seed: int,
    steps: int,
    evaluation: dict[str, Any],
    net_arch: Sequence[int],
    deviation_model: DeviationModelManifest | None = None,
) -> Manifest:
    """The one writer of `manifest.json`, beside an already written `policy.zip`.

    Everything the loader checks comes from the profile and the file itself (observation spec,
    action table, battery, network, sha256); the trainer supplies what it alone knows.
    """
    from datetime import UTC, datetime

    from controller.price_files import atomic_write_text

    manifest = Manifest.model_validate(
        {
            "schema": MANIFEST_SCHEMA,
            "name": name,
            "profile": profile.name,
            "algorithm": "DQN",
            "observation": profile.observation_dict(),
            "action_table": {str(k): v for k, v in ACTION_TABLE.items()},
            "battery": profile.battery.as_dict(),
            "training_series": training_series,
            "hyperparameters": hyperparameters,
            "seed": seed,
            "steps": steps,
            "evaluation": evaluation,
            "library_versions": library_versions(),
            "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "policy_sha256": sha256_file(out / POLICY_FILE),
            "network": network_for(profile, net_arch).model_dump(),
            "deviation_model": None if deviation_model is None else deviation_model.model_dump(),
        }
    )
    atomic_write_text(out / MANIFEST_FILE, manifest.dump())
    return manifest
