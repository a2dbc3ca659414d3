"""Which bundle the daemon serves, switched atomically: `policy.model_dir` as a symlink.

A retrain writes each candidate into its own new directory under `bundles/` beside the link
and never touches a bundle once written. Promotion is one `rename(2)` of a fresh symlink over
`policy.model_dir` (readers see the old bundle or the new one, never a mix), after the old
target has been recorded in `<model_dir>.previous` for `retrain --rollback`, which swaps the
two. The daemon resolves the link again on each SIGHUP reload. Links inside the state dir are
relative, so the state dir can be moved or restored from a backup as a whole.
"""

from __future__ import annotations

import os
from pathlib import Path

from controller.errors import RtpBatteryError
from controller.stores.state_dir import fsync_path


class BundleSlotError(RtpBatteryError):
    """`policy.model_dir` cannot be switched (not a symlink, no previous bundle, …)."""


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

    def new_bundle_dir(self, name: str) -> Path:
        """A directory for a new bundle that does not exist yet."""
        self.bundles_dir.mkdir(parents=True, exist_ok=True)
        candidate, k = self.bundles_dir / name, 1
        while candidate.exists():
            k += 1
            candidate = self.bundles_dir / f"{name}-{k}"
        return candidate

    def promote(self, bundle: Path) -> Path:
        """Serve `bundle` (its files synced to disk first, so a power cut never leaves the
        link at a half-written bundle); the bundle served until now becomes the previous one.
        Returns it."""
        _sync_tree(bundle)
        old = self.current()
        _switch(self.previous_link, old)
        _switch(self.link, bundle)
        return old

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
