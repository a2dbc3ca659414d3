"""Which bundle the daemon serves, switched atomically: `policy.model_dir` as a symlink.

A retrain writes each candidate into its own new directory under `bundles/` beside the link
and never touches a bundle once written. Promotion is one `rename(2)` of a fresh symlink over
`policy.model_dir` (readers see the old bundle or the new one, never a mix), after the old
target has been recorded in `<model_dir>.previous` for `retrain --rollback`, which swaps the
two. The daemon resolves the link again on each SIGHUP reload. Links inside the state dir are
relative, so the state dir can be moved or restored from a backup as a whole.

Two retrains at once (the timer and a manual run) once trained into the same directory and
both promoted it, leaving `model` and `model.previous` at one bundle. So:

* whoever switches the links (a retrain, a rollback) first takes `lock()`: a `flock` on the
  `bundles/` directory (stores/instance_lock.py's mechanism, the pid in `retrain.pid` beside
  the link for the loser's message); a second one fails at once with `BundleSlotBusyError`;
* a candidate trains in a directory made by `mkdtemp` (`bundles/.candidate-<name>-<random>`),
  so no two share one even without the lock, and gets its final name (without the prefix)
  only when it is promoted. A `.candidate-*` directory is therefore always a retrain in
  progress or one that was killed; the next holder of the lock removes the latter
  (`remove_leftovers`);
* promoting the bundle already served, or rolling back to it, is refused: either would make
  `model.previous` name the bundle `model` serves.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from pathlib import Path

from controller.errors import RtpBatteryError
from controller.stores.instance_lock import DirectoryHeldError, DirectoryLock, try_lock_directory
from controller.stores.state_dir import fsync_path

__all__ = ["BundleSlot", "BundleSlotError"]

log = logging.getLogger(__name__)

CANDIDATE_PREFIX = ".candidate-"
LOCK_PID_FILE_NAME = "retrain.pid"


class BundleSlotError(RtpBatteryError):
    """`policy.model_dir` cannot be switched (not a symlink, no previous bundle, …)."""


class BundleSlotBusyError(BundleSlotError):
    """Another retrain (or rollback) holds the bundles directory's lock."""

    def __init__(self, bundles_dir: Path, holder_pid: int | None, pid_file: Path) -> None:
        holder = f"pid {holder_pid}" if holder_pid is not None else f"{pid_file} names no pid"
        hint = f"`kill {holder_pid}`" if holder_pid is not None else f"`fuser -v {bundles_dir}`"
        super().__init__(
            f"another retrain or rollback ({holder}) is switching the bundles in {bundles_dir} "
            "(it holds a lock on that directory); nothing was done: wait for it to finish "
            f"(`systemctl status rtp-battery-retrain`), or stop it ({hint}) and run this again"
        )
        self.bundles_dir = bundles_dir
        self.holder_pid = holder_pid


class BundleSlot:
    """The symlink `policy.model_dir`, its `.previous` companion and the bundles they name."""

    def __init__(self, model_dir: Path) -> None:
        self.link = model_dir.absolute()
        self.previous_link = self.link.with_name(self.link.name + ".previous")
        self.bundles_dir = self.link.parent / "bundles"

    def check(self) -> None:
        """BundleSlotError saying what to do unless `policy.model_dir` is a switchable link."""
        if not self.link.is_symlink():
            raise BundleSlotError(
                f"policy.model_dir {self.link} is not a symlink, so a retrain could not switch "
                "it; put the bundle under the state dir and point a link at it, e.g.\n"
                f"  mkdir -p STATE/bundles && cp -r {self.link} STATE/bundles/initial && "
                "ln -s bundles/initial STATE/model\n"
                'and set [policy] model_dir = "STATE/model" (STATE: the state_dir)'
            )
        if not self.link.exists():
            raise BundleSlotError(f"policy.model_dir {self.link} points at nothing")
        if not os.access(self.link.parent, os.W_OK):
            raise BundleSlotError(f"{self.link.parent} is not writable: the link cannot switch")

    def current(self) -> Path:
        """The bundle served now."""
        return self.link.resolve(strict=True)

    def previous(self) -> Path | None:
        """The bundle served before the last switch (None: there was none)."""
        if not self.previous_link.is_symlink():
            return None
        return self.previous_link.resolve()

    def lock(self) -> DirectoryLock:
        """Hold the right to switch the links and to create or remove candidates, or raise
        `BundleSlotBusyError` naming the holder at once (never waits)."""
        self.bundles_dir.mkdir(parents=True, exist_ok=True)
        pid_file = self.link.parent / LOCK_PID_FILE_NAME
        try:
            return try_lock_directory(self.bundles_dir, pid_file)
        except DirectoryHeldError as error:
            raise BundleSlotBusyError(self.bundles_dir, error.holder_pid, pid_file) from None
        except OSError as error:
            raise BundleSlotError(f"cannot lock {self.bundles_dir} ({error})") from error

    def new_candidate_dir(self, name: str) -> Path:
        """A new, empty directory of its own for a candidate (`mkdtemp`: unique even if two
        retrains ran at once), named `.candidate-<name>-<random>` until it is promoted."""
        self.bundles_dir.mkdir(parents=True, exist_ok=True)
        return Path(tempfile.mkdtemp(prefix=f"{CANDIDATE_PREFIX}{name}-", dir=self.bundles_dir))

    @staticmethod
    def final_name(candidate: Path) -> str:
        """The name a candidate is promoted under (and trains its manifest with)."""
        return candidate.name.removeprefix(CANDIDATE_PREFIX)

    def remove_leftovers(self) -> list[Path]:
        """Delete the candidates of retrains that were killed; call only holding `lock()`,
        which proves that no retrain is still training into one. Returns what was deleted."""
        if not self.bundles_dir.is_dir():
            return []
        served = {self.current(), self.previous()}
        removed = []
        for path in sorted(self.bundles_dir.glob(f"{CANDIDATE_PREFIX}*")):
            if path.is_dir() and not path.is_symlink() and path.resolve() not in served:
                shutil.rmtree(path)
                log.warning("removed %s, left by a retrain that did not finish", path)
                removed.append(path)
        return removed

    def promote(self, bundle: Path) -> Path:
        """Serve `bundle` (its files synced to disk first, so a power cut never leaves the
        link at a half-written bundle); the bundle served until now becomes the previous one.
        A `.candidate-*` directory is renamed to its final name first. Returns the bundle
        now served; BundleSlotError if it is the one served already."""
        old = self.current()
        if bundle.resolve() == old:
            raise BundleSlotError(
                f"{bundle} is already served by {self.link}: promoting it again would make "
                f"{self.previous_link} name it too, and lose the bundle to roll back to"
            )
        bundle = self._finish(bundle)
        _sync_tree(bundle)
        _switch(self.previous_link, old)
        _switch(self.link, bundle)
        return bundle

    def _finish(self, bundle: Path) -> Path:
        """A candidate under its final name (a free one: `-2`, `-3`, … if taken)."""
        if not bundle.name.startswith(CANDIDATE_PREFIX):
            return bundle
        name = self.final_name(bundle)
        final, k = bundle.with_name(name), 1
        while final.exists() or final.is_symlink():
            k += 1
            final = bundle.with_name(f"{name}-{k}")
        bundle.rename(final)
        return final

    def rollback(self) -> Path:
        """Serve the previous bundle again (the current one becomes the previous). Returns
        the bundle now served; BundleSlotError when there is no previous one."""
        previous = self.previous()
        if previous is None or not previous.is_dir():
            raise BundleSlotError(
                f"no previous bundle to roll back to ({self.previous_link} is missing or "
                "dangling): nothing was promoted since the link was set up"
            )
        current = self.current()
        if previous == current:
            raise BundleSlotError(
                f"{self.previous_link} and {self.link} both name {current}: a rollback would "
                "serve the same bundle and change nothing; point "
                f"{self.previous_link} at the bundle to go back to (ln -sfn bundles/NAME "
                f"{self.previous_link}) and run --rollback again"
            )
        _switch(self.link, previous)
        _switch(self.previous_link, current)
        return previous


def _switch(link: Path, target: Path) -> None:
    """Point `link` at `target` atomically (a new link renamed over the old), durably."""
    target = target.resolve()
    try:  # against the real directory: under DynamicUser /var/lib/X is a link to private/X
        shown: Path | str = target.relative_to(link.parent.resolve())
    except ValueError:
        shown = target
    tmp = link.with_name(f".{link.name}.new-{os.getpid()}")
    tmp.unlink(missing_ok=True)
    os.symlink(shown, tmp)
    os.replace(tmp, link)
    fsync_path(link.parent)


def _sync_tree(directory: Path) -> None:
    """fsync every file under `directory`, then the directories."""
    for path in sorted(directory.rglob("*")):
        if path.is_file():
            fsync_path(path)
    fsync_path(directory)
    fsync_path(directory.parent)
