"""SB3 DQN policy adapter: loads a verified bundle and answers argmax-Q with the Q-values.

One class serves offline evaluation and the live daemon, so both make the decision through
the same code: `torch.no_grad()` forward of the Q-network on one float32 observation, then
argmax — exactly what `DQN.predict(obs, deterministic=True)` does (a test checks that).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from controller.core.actions import Action
from controller.core.decision import PolicyDecision
from controller.core.profiles import Profile
from controller.errors import ModelBundleError
from controller.model_bundle import Manifest, check_compatible, read_manifest, verify_policy_file


class Sb3DqnPolicy:
    """A loaded DQN; `model_id` is `<name>@<sha256 prefix>` for ledgers and metrics."""

    def __init__(self, model: object, model_id: str, manifest: Manifest | None = None) -> None:
        import torch

        torch.set_num_threads(1)
        self._torch = torch
        self._model = model
        self.model_id = model_id
        self.manifest = manifest

    @classmethod
    def load(cls, bundle_dir: Path, profile: Profile) -> Sb3DqnPolicy:
        """Verify manifest and sha256, then load. Every failure is a ModelBundleError."""
        manifest = read_manifest(bundle_dir)
        check_compatible(manifest, profile, str(bundle_dir))
        path = verify_policy_file(bundle_dir, manifest)
        from stable_baselines3 import DQN

        try:
            model = DQN.load(path, device="cpu")
        except Exception as error:  # a corrupt zip raises many kinds of error
            raise ModelBundleError(
                f"{path} could not be loaded by stable-baselines3: {error}"
            ) from None
        shape = getattr(model.observation_space, "shape", None)
        if shape != (profile.observation.length,) or getattr(model.action_space, "n", 0) != len(
            Action
        ):
            raise ModelBundleError(
                f"{path}: spaces {shape} / {model.action_space} do not match "
                f"the manifest's observation length {manifest.observation.length}"
            )
        return cls(model, f"{manifest.name}@{manifest.policy_sha256[:12]}", manifest)

    @property
    def q_network(self) -> object:
        """The torch Q-network (for batched evaluation of whole tables)."""
        return self._model.q_net  # type: ignore[attr-defined]

    def q_values(self, observation: NDArray[np.float32]) -> NDArray[np.float32]:
        """Q-value per action for one observation."""
        policy = self._model.policy  # type: ignore[attr-defined]
        with self._torch.no_grad():
            tensor, _ = policy.obs_to_tensor(np.asarray(observation, dtype=np.float32))
            values = policy.q_net(tensor)
        return np.asarray(values.cpu().numpy()[0], dtype=np.float32)

    def decide(self, observation: NDArray[np.float32]) -> PolicyDecision:
        """Greedy action (first index wins ties, as torch.argmax does)."""
        values = self.q_values(observation)
        return PolicyDecision(Action(int(np.argmax(values))), tuple(float(v) for v in values))
