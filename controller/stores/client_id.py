"""The MQTT client id of one install: a readable base plus a random suffix kept in its state dir.

An MQTT broker disconnects a client when another one connects with the same client id, and
an ACL cannot stop that (mosquitto's `%c` patterns act on topics, not on CONNECT). A
predictable id (`rtp-battery-controller-home`) therefore let any account on the broker — the
read-only `dashboard` one included — knock the controller (or the battery) off the broker at
will. The suffix is drawn once per install (48 random bits), kept in the state dir, which only
the service's user reads, and reused at every start, so the broker sees one stable id per
install and nobody else can know it.

Why not mosquitto's `use_username_as_clientid true`: the daemon and `decide-once` share the
`controller` account and would then kick each other off, and every owner's broker (Home
Assistant's add-on, a NAS) would need that setting; the suffix works with any broker.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import secrets
import tempfile
from pathlib import Path

from controller.stores.state_dir import fsync_path

__all__ = ["SUFFIX_FILE_NAME", "install_client_id"]

log = logging.getLogger(__name__)

SUFFIX_FILE_NAME = "mqtt_client_suffix"
_SUFFIX = re.compile(r"^[0-9a-f]{12}$")


def install_client_id(base: str, state_dir: Path | None) -> str:
    """`base-<suffix>`: the suffix read from `state_dir`, or drawn and saved there first.

    A state dir that cannot hold the file (read-only, a dry run) gets a suffix for this
    process only, logged; so does no state dir at all (`simulator battery` without
    `--state-dir`): the id is still unguessable, just not stable across starts.
    """
    if state_dir is None:
        return f"{base}-{secrets.token_hex(6)}"
    path = state_dir / SUFFIX_FILE_NAME
    suffix = _read(path)
    if suffix is not None:
        return f"{base}-{suffix}"
    try:
        suffix = _create(path, secrets.token_hex(6))
    except OSError as error:
        suffix = secrets.token_hex(6)
        log.warning(
            "cannot keep the MQTT client id suffix in %s (%s); using one for this run",
            path,
            error.strerror or error,
        )
    return f"{base}-{suffix}"


def _read(path: Path) -> str | None:
    """The saved suffix, or None when missing or not one of ours (it is then drawn anew)."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return None
    return text if _SUFFIX.match(text) else None


def _create(path: Path, suffix: str) -> str:
    """Save `suffix` durably unless another process saved one first; the suffix in force.

    Written to a private temporary file (mode 0600 from the start), fsynced, then linked into
    place: `link` fails when the name exists, so the first writer wins and a racing second
    start reads the first one's suffix instead of replacing it. A damaged file is replaced."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w", encoding="ascii") as file:
            file.write(suffix + "\n")
            file.flush()
            os.fsync(file.fileno())
        if path.exists() and _read(path) is None:
            path.unlink()  # not one of ours
        try:
            os.link(temporary, path)
        except FileExistsError:
            return _read(path) or suffix
        fsync_path(path.parent)
        return suffix
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temporary)
