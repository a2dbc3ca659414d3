"""The owner's mode on disk: `owner_mode.json` under the state directory.

Written whole to a temporary file, fsynced and renamed over the old one, so a crash leaves
the old mode or the new one, never half of either; read once at start-up. A missing file is
the never-set `auto`. A file that exists but does not parse is refused with `StateFileError`
(the daemon does not start): silently starting in `auto` could discharge a battery the owner
had set to `idle` to keep for an outage.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from controller.core.owner_mode import ModeName, OwnerMode
from controller.errors import StateFileError
from controller.stores.state_dir import fsync_path

__all__ = ["FILE_NAME", "OwnerModeFile"]

FILE_NAME = "owner_mode.json"


class _Stored(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    schema_version: int = Field(alias="schema", ge=1, le=1)
    mode: ModeName
    until_utc: float | None = Field(allow_inf_nan=False)
    set_at_utc: float = Field(allow_inf_nan=False)
    revision: int = Field(ge=0)


class OwnerModeFile:
    """Load and save the owner's mode (see the module docstring)."""

    def __init__(self, state_dir: Path) -> None:
        self.path = state_dir / FILE_NAME

    def load(self) -> OwnerMode:
        """The stored mode, `auto` if none was ever set; StateFileError for a bad file."""
        try:
            text = self.path.read_bytes()
        except FileNotFoundError:
            return OwnerMode()
        except OSError as error:
            raise StateFileError(str(self.path), f"cannot be read ({error})") from error
        try:
            stored = _Stored.model_validate_json(text)
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(p) for p in first["loc"]) or "file"
            raise StateFileError(
                str(self.path),
                f"is not a valid owner's mode ({where}: {first['msg']})",
                "fix it, or delete it to start in mode auto",
            ) from None
        return OwnerMode(stored.mode, stored.until_utc, stored.set_at_utc, stored.revision)

    def save(self, mode: OwnerMode) -> None:
        """Replace the stored mode atomically and durably."""
        data = {
            "schema": 1,
            "mode": mode.mode,
            "until_utc": mode.until_utc,
            "set_at_utc": mode.set_at_utc,
            "revision": mode.revision,
        }
        tmp = self.path.with_name(f".{FILE_NAME}.new-{os.getpid()}")
        try:
            with tmp.open("w") as handle:
                json.dump(data, handle)
                handle.flush()
                os.fsync(handle.fileno())
            tmp.replace(self.path)
            fsync_path(self.path.parent)
        except OSError as error:
            raise StateFileError(str(self.path), f"cannot be written ({error})") from error
