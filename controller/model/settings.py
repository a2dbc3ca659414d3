"""`[policy]`: which trained bundle decides, checked where the model is read (bundle.py,
loader.py); docs/ARCHITECTURE.md."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, field_validator

from controller.errors import ModelBundleError
from controller.setting_fields import Section

__all__ = ["BUNDLE_ADVICE", "PolicySettings"]

BUNDLE_ADVICE = (
    "point [policy] model_dir (or RTP_BATTERY_POLICY__MODEL_DIR) at a model bundle: a "
    "directory with manifest.json and policy.zip, e.g. models/default"
)


class PolicySettings(Section):
    """Which trained model decides."""

    model_dir: Path = Field(Path("models/default"), description="model bundle directory")
    profile: str | None = Field(
        None, description="MDP profile the bundle must match (default: the bundle's own)"
    )

    @field_validator("model_dir")
    @classmethod
    def _not_a_file(cls, path: Path) -> Path:
        """A file is never a bundle; a missing directory is refused where it is read
        (`checked_model_dir`), since a retrain or a test may create it later."""
        if path.exists() and not path.is_dir():
            raise ValueError(f"{path} is a file, not a bundle directory; {BUNDLE_ADVICE}")
        return path

    def checked_model_dir(self) -> Path:
        """`model_dir` if it is a directory, else a ModelBundleError naming policy.model_dir
        (rather than the NotADirectoryError or bare "manifest.json not found" of reading it)."""
        path = self.model_dir
        if not path.is_dir():
            problem = "is not a directory" if path.exists() else "does not exist"
            raise ModelBundleError(f"policy.model_dir {path} {problem}; {BUNDLE_ADVICE}")
        return path

    def resolved_profile(self) -> str:
        """The profile to serve: the configured one, or the one the bundle was trained for."""
        if self.profile:
            return self.profile
        from controller.model.bundle import read_manifest

        try:
            return read_manifest(self.checked_model_dir()).profile
        except ModelBundleError as error:
            if str(error).startswith("policy.model_dir"):
                raise
            raise ModelBundleError(f"policy.model_dir: {error}") from None
