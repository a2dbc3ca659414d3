"""The one loader and forward pass of a model bundle, for the daemon, evaluation and benchmarks.

Loading never unpickles an object. `DQN.load` would: SB3 stores the policy class as a pickled
reference inside the zip's `data`, and a crafted zip with a recomputed manifest sha256 would run
its code. Instead the Q-network is *built* from the manifest's `network` entry — a kind from the
allow-list `NETWORK_BUILDERS` of this project's own classes — and only its weights are read
from the zip's `policy.pth` with `torch.load(weights_only=True)`, strictly (every tensor, every
shape). Anything else is a ModelBundleError.

The forward pass is `torch.no_grad()` of that network on float32 observations, then argmax —
what `DQN.predict(obs, deterministic=True)` does (a test checks it). `q_values_batch` runs the
same network on many rows at once for the benchmarks' whole-table evaluation, so live, offline
and benchmark decisions come from the same weights through the same module.
"""

from __future__ import annotations

import io
import math
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.decision import PolicyDecision
from controller.core.deviation_model import DeviationModel
from controller.core.profiles import Profile
from controller.errors import ModelBundleError
from controller.model.bundle import (
    Manifest,
    NetworkManifest,
    check_compatible,
    network_for,
    read_manifest,
    verify_policy_file,
)
from controller.model.deviation import load_deviation_model

__all__ = ["Sb3DqnPolicy"]

WEIGHTS_MEMBER = "policy.pth"
"""SB3's policy state dict inside policy.zip (tensors only)."""
ONLINE_PREFIX = "q_net."
"""Keys of the online Q-network in SB3's DQNPolicy state dict (`q_net_target.` is not served)."""
MAX_WEIGHTS_BYTES = 64 * 1024 * 1024


def _spaces(obs_length: int) -> tuple[Any, Any]:
    from gymnasium import spaces

    box = spaces.Box(-np.inf, np.inf, shape=(obs_length,), dtype=np.float32)
    return box, spaces.Discrete(len(Action))


def _build_mlp_q(obs_length: int, net_arch: list[int]) -> Any:
    from stable_baselines3.common.torch_layers import FlattenExtractor
    from stable_baselines3.dqn.policies import QNetwork

    box, actions = _spaces(obs_length)
    return QNetwork(box, actions, FlattenExtractor(box), obs_length, net_arch)


def _build_plan_hint_q(obs_length: int, net_arch: list[int]) -> Any:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    from controller.model.plan_hint import PlanHintQNetwork

    box, actions = _spaces(obs_length)
    return PlanHintQNetwork(box, actions, FlattenExtractor(box), obs_length, net_arch)


NETWORK_BUILDERS: dict[str, Callable[[int, list[int]], Any]] = {
    "mlp_q": _build_mlp_q,
    "plan_hint_q": _build_plan_hint_q,
}


def read_weights(path: Path) -> dict[str, Any]:
    """The online Q-network's tensors from policy.zip's `policy.pth` (no objects unpickled)."""
    import torch

    try:
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo(WEIGHTS_MEMBER)
            if info.file_size > MAX_WEIGHTS_BYTES:
                raise ModelBundleError(f"{path}: {WEIGHTS_MEMBER} is {info.file_size} bytes")
            data = archive.read(info)
        state = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except ModelBundleError:
        raise
    except KeyError:
        raise ModelBundleError(f"{path} has no {WEIGHTS_MEMBER}: not an SB3 DQN bundle") from None
    except Exception as error:  # zipfile, torch and pickle raise many kinds of error
        raise ModelBundleError(
            f"{path} could not be loaded ({type(error).__name__}: {error}); the file is "
            "corrupt or not a weights-only checkpoint — restore the bundle or retrain"
        ) from None
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise ModelBundleError(f"{path}: {WEIGHTS_MEMBER} is not a dict of named tensors")
    return {k[len(ONLINE_PREFIX) :]: v for k, v in state.items() if k.startswith(ONLINE_PREFIX)}


def build_q_network(spec: NetworkManifest, obs_length: int, weights: dict[str, Any]) -> Any:
    """Build the allow-listed network and load `weights` into it, strictly and finite."""
    import torch

    builder = NETWORK_BUILDERS.get(spec.kind)
    if builder is None:  # the manifest model forbids it already; kept for a hand-made spec
        raise ModelBundleError(
            f"network kind {spec.kind!r} is not one of {sorted(NETWORK_BUILDERS)}"
        )
    network = builder(obs_length, list(spec.net_arch))
    try:
        network.load_state_dict(weights, strict=True)
    except RuntimeError as error:
        first = str(error).splitlines()[0:3]
        raise ModelBundleError(
            f"weights do not fit a {spec.kind} network {spec.net_arch} on {obs_length} inputs: "
            + " ".join(first)
        ) from None
    if not all(bool(torch.isfinite(t).all()) for t in network.state_dict().values()):
        raise ModelBundleError("weights contain NaN or infinity; retrain the model")
    network.eval()
    return network


def _deviation_model(
    bundle_dir: Path, manifest: Manifest, profile: Profile
) -> DeviationModel | None:
    """The bundle's model when it has one; a profile whose hint plans on one requires it."""
    needed = profile.slot_observation is not None and profile.slot_observation.needs_deviation_model
    if manifest.deviation_model is None and not needed:
        return None
    try:
        return load_deviation_model(bundle_dir, manifest)
    except ModelBundleError as error:
        raise ModelBundleError(f"{bundle_dir}: {error}") from None


class Sb3DqnPolicy:
    """A loaded Q-network; `model_id` is `<name>@<sha256 prefix>` for ledgers and metrics,
    `+dev<sha256 prefix>` added when the bundle carries a deviation model."""

    def __init__(
        self,
        q_network: Any,
        model_id: str,
        manifest: Manifest | None = None,
        deviation_model: DeviationModel | None = None,
    ) -> None:
        import torch

        torch.set_num_threads(1)
        self._torch = torch
        self._q_net = q_network
        self.model_id = model_id
        self.manifest = manifest
        self.deviation_model = deviation_model
        """The bundle's deviation model (a `da5-sdp` hint plans on it); None without one."""

    @classmethod
    def load(cls, bundle_dir: Path, profile: Profile) -> Sb3DqnPolicy:
        """Verify manifest and sha256, build the network, load its weights.

        Every failure is a ModelBundleError that names the bundle.
        """
        bundle_dir = Path(bundle_dir)
        manifest = read_manifest(bundle_dir)
        check_compatible(manifest, profile, str(bundle_dir))
        path = verify_policy_file(bundle_dir, manifest)
        spec = manifest.resolved_network(profile)
        weights = read_weights(path)
        try:
            network = build_q_network(spec, profile.observation_length, weights)
        except ModelBundleError as error:
            raise ModelBundleError(f"{bundle_dir}: {error}") from None
        deviation = _deviation_model(bundle_dir, manifest, profile)
        model_id = f"{manifest.name}@{manifest.policy_sha256[:12]}"
        if manifest.deviation_model is not None:  # the ledger says which model version planned
            model_id += f"+dev{manifest.deviation_model.sha256[:12]}"
        return cls(network, model_id, manifest, deviation)

    @classmethod
    def from_policy_zip(cls, path: Path, profile: Profile, net_arch: list[int]) -> Sb3DqnPolicy:
        """A bare `policy.zip` with no manifest (the training-speed reference runs of stock
        SB3 write only that): the profile's network, the same weights-only loading."""
        spec = network_for(profile, net_arch)
        network = build_q_network(spec, profile.observation_length, read_weights(path))
        return cls(network, f"{path.parent.name}@unverified")

    @property
    def q_network(self) -> Any:
        """The torch Q-network (for copying into the fast trainer's numpy network)."""
        return self._q_net

    def q_values_batch(self, observations: NDArray[np.float32]) -> NDArray[np.float32]:
        """Q-value per action for each row of a 2-D float32 array."""
        with self._torch.inference_mode():
            tensor = self._torch.as_tensor(np.asarray(observations, dtype=np.float32))
            values = self._q_net(tensor)
        return np.asarray(values.cpu().numpy(), dtype=np.float32)

    def forward(self, observations: NDArray[np.float32]) -> NDArray[np.float32]:
        """Alias of `q_values_batch` with the numpy network's name (whole-table evaluation)."""
        return self.q_values_batch(observations)

    def q_values(self, observation: NDArray[np.float32]) -> NDArray[np.float32]:
        """Q-value per action for one observation."""
        rows = np.asarray(observation, dtype=np.float32).reshape(1, -1)
        return np.asarray(self.q_values_batch(rows)[0], dtype=np.float32)

    def decide(self, observation: NDArray[np.float32]) -> PolicyDecision:
        """Greedy action (first index wins ties, as torch.argmax does).

        Non-finite Q-values raise: the core turns that into a `policy_error` idle.
        """
        values = self.q_values(observation)
        if not all(math.isfinite(float(v)) for v in values):
            raise ValueError(f"Q-values are not finite: {values.tolist()}")
        return PolicyDecision(Action(int(np.argmax(values))), tuple(float(v) for v in values))
