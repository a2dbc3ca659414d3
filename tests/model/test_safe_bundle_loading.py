"""Loading a model bundle never unpickles objects (issue: safe model loading).

A crafted policy.zip with a recomputed sha256 passes the manifest check; what must stop it is
the loader: the network is built from the manifest's allow-listed kind and only tensors are
read. Bundles written before the manifest recorded the network keep loading, with the same
Q-values as SB3's own loader.
"""

from __future__ import annotations

import base64
import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from controller.core.profiles import get_profile
from controller.errors import ModelBundleError
from controller.model.bundle import read_manifest, sha256_file
from controller.model.loader import Sb3DqnPolicy
from simulator.shared_data import REPO_ROOT
from tests.conftest import run_cli

DEFAULT = REPO_ROOT / "models" / "da-hourly"
RESULTS = REPO_ROOT / "benchmarks" / "results"
OLD_BUNDLES = [DEFAULT, *sorted(RESULTS.glob("paper_protocol_models*/*"))]


class _Marker:
    """Pickles to a call that writes a file: proof that code ran on load."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (exec, (f"open({str(self.path)!r}, 'w').write('pwned')",))


def _rewrite_zip(bundle: Path, member: str, payload: bytes) -> None:
    zip_path = bundle / "policy.zip"
    members = {}
    with zipfile.ZipFile(zip_path) as archive:
        for name in archive.namelist():
            members[name] = archive.read(name)
    members[member] = payload
    with zipfile.ZipFile(zip_path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["policy_sha256"] = sha256_file(zip_path)  # an attacker recomputes it
    (bundle / "manifest.json").write_text(json.dumps(manifest))


def _copy(tmp_path: Path) -> Path:
    bundle = tmp_path / "bundle"
    shutil.copytree(DEFAULT, bundle)
    return bundle


def test_a_malicious_pickle_in_the_zip_data_never_runs(tmp_path: Path) -> None:
    bundle = _copy(tmp_path)
    marker = tmp_path / "pwned"
    with zipfile.ZipFile(bundle / "policy.zip") as archive:
        data = json.loads(archive.read("data"))
    evil = base64.b64encode(pickle.dumps(_Marker(marker))).decode()
    data["policy_class"][":serialized:"] = evil
    data["observation_space"][":serialized:"] = evil
    _rewrite_zip(bundle, "data", json.dumps(data).encode())
    policy = Sb3DqnPolicy.load(bundle, get_profile("da"))
    assert not marker.exists(), "loading ran code from the bundle"
    assert policy.q_values(np.zeros(119, dtype=np.float32)).shape == (3,)


def test_a_malicious_pickle_as_weights_is_refused_without_running(tmp_path: Path) -> None:
    bundle = _copy(tmp_path)
    marker = tmp_path / "pwned"
    buffer = io.BytesIO()
    import torch

    torch.save({"q_net.q_net.0.weight": _Marker(marker)}, buffer)
    _rewrite_zip(bundle, "policy.pth", buffer.getvalue())
    with pytest.raises(ModelBundleError, match="could not be loaded"):
        Sb3DqnPolicy.load(bundle, get_profile("da"))
    assert not marker.exists()


def test_an_unknown_network_kind_is_refused(tmp_path: Path) -> None:
    bundle = _copy(tmp_path)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["network"] = {"kind": "os.system", "net_arch": [64, 64]}
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelBundleError, match="not a valid manifest"):
        Sb3DqnPolicy.load(bundle, get_profile("da"))


def test_weights_of_the_wrong_shape_are_refused(tmp_path: Path) -> None:
    bundle = _copy(tmp_path)
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["network"] = {"kind": "plan_hint_q", "net_arch": [32, 32]}
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ModelBundleError, match="do not fit"):
        Sb3DqnPolicy.load(bundle, get_profile("da"))


@pytest.mark.parametrize(
    "bundle", OLD_BUNDLES, ids=[f"{b.parent.name}/{b.name}" for b in OLD_BUNDLES]
)
def test_bundles_written_before_the_network_was_recorded_load_and_agree_with_sb3(
    bundle: Path,
) -> None:
    from stable_baselines3 import DQN

    manifest = read_manifest(bundle)
    assert manifest.network is None  # written by earlier trainers
    profile = get_profile(manifest.profile)
    policy = Sb3DqnPolicy.load(bundle, profile)
    from controller.model.plan_hint import PlanHintDQNPolicy

    # trusted files: SB3's own loader (given the hint class, which has moved since they were
    # written: our loader never follows the pickled module path)
    custom = {"policy_class": PlanHintDQNPolicy} if profile.observation.hint != "none" else {}
    reference = DQN.load(bundle / "policy.zip", device="cpu", custom_objects=custom)
    rows = np.random.default_rng(0).normal(0, 1, (32, profile.observation.length))
    rows = rows.astype(np.float32)
    ours = policy.q_values_batch(rows)
    import torch

    with torch.no_grad():
        theirs = reference.q_net(torch.as_tensor(rows)).numpy()
    np.testing.assert_array_equal(ours, theirs)
    assert [policy.decide(r).action for r in rows] == list(reference.predict(rows, True)[0])


def test_check_config_loads_the_weights_of_a_truncated_zip_with_a_recomputed_sha(
    tmp_path: Path,
) -> None:
    bundle = _copy(tmp_path)
    zip_path = bundle / "policy.zip"
    zip_path.write_bytes(zip_path.read_bytes()[:5000])
    manifest = json.loads((bundle / "manifest.json").read_text())
    manifest["policy_sha256"] = sha256_file(zip_path)
    (bundle / "manifest.json").write_text(json.dumps(manifest))
    config = tmp_path / "controller.toml"
    config.write_text(f'state_dir = "{tmp_path / "state"}"\n[policy]\nmodel_dir = "{bundle}"\n')
    proc = run_cli("controller", "check-config", "--config", str(config))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2, err
    assert "could not be loaded" in err
