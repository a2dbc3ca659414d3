"""Typed errors shared by every layer.

Each outside input has its own failure class so callers (CLI, daemon, metrics) can tell a
malformed file from an unreachable server without parsing messages. Messages always say what
to do next.
"""

from __future__ import annotations

from controller.core.errors import (
    HomeEnergyCoverageError,
    HomeEnergyFileError,
    InputFileError,
    PriceFeedEmpty,
    PriceFeedError,
    PriceFeedMalformed,
    PriceFeedUnavailable,
    PriceFileError,
    PriceGapError,
    PriceSeriesTooShortError,
    RtpBatteryError,
)

__all__ = [
    "CorruptDatabaseError",
    "HomeEnergyCoverageError",
    "HomeEnergyFileError",
    "InputFileError",
    "InstanceLockedError",
    "LedgerError",
    "ModelBundleError",
    "PortBindError",
    "PriceFeedEmpty",
    "PriceFeedError",
    "PriceFeedMalformed",
    "PriceFeedUnavailable",
    "PriceFileError",
    "PriceGapError",
    "PriceSeriesTooShortError",
    "ReplayRangeError",
    "RtpBatteryError",
    "StateDirError",
    "StateFileError",
    "StorageWriteError",
    "TickAborted",
]


class TickAborted(RtpBatteryError):
    """The daemon is stopping and a request of the tick was abandoned: the tick ends without
    deciding. Not a PriceFeedError on purpose — a feed failure past the decide-by minute is a
    `stale_prices` decision, a shutdown is no decision at all."""


class StorageWriteError(RtpBatteryError):
    """A write to a store under the state dir failed: the disk is full, an I/O error, a
    read-only remount. The loop treats caches as expendable and a ledger it cannot write as
    a reason to idle (controller/app/storage_guard.py); the message names the file."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: cannot be written ({problem}); free space in the state dir")
        self.path = path
        self.problem = problem


class ModelBundleError(RtpBatteryError):
    """A model bundle is missing, corrupted, or does not match the profile it is used with."""


class StateDirError(RtpBatteryError):
    """The state directory cannot hold the controller's files: a file, read-only, /proc, …."""

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"state dir {path}: {problem}")
        self.path = path
        self.problem = problem


class InstanceLockedError(RtpBatteryError):
    """Another controller holds the state directory's lock, so this one must not run."""

    def __init__(self, state_dir: str, holder_pid: int | None, pid_file: str) -> None:
        holder = f"pid {holder_pid}" if holder_pid is not None else f"{pid_file} names no pid"
        stop_hint = (
            f"`kill {holder_pid}`" if holder_pid is not None else f"`fuser -v {state_dir}` finds it"
        )
        super().__init__(
            f"another rtp-battery controller ({holder}) is running on state dir {state_dir} "
            f"(it holds a lock on the directory itself); stop it first (systemctl stop, or "
            f"{stop_hint}), give this one "
            "another state_dir, or use `rtp-battery controller decide-once --dry-run`, which "
            "needs no lock"
        )
        self.state_dir = state_dir
        self.holder_pid = holder_pid
        self.pid_file = pid_file


class StateFileError(RtpBatteryError):
    """A SQLite file under the state directory cannot be opened (locked, unreadable, I/O)."""

    def __init__(self, path: str, problem: str, advice: str = "") -> None:
        super().__init__(f"{path}: {problem}" + (f"; {advice}" if advice else ""))
        self.path = path
        self.problem = problem


class CorruptDatabaseError(StateFileError):
    """A state file exists but is not a usable database: corrupt, not SQLite, empty, wrong schema.

    Cache stores move such a file aside and start empty; the ledger refuses to start instead.
    """


class LedgerError(StateFileError):
    """The decision ledger exists but is unusable; it is never recreated behind the user's back.

    Recreating it would lose the history and let an hour already decided be decided again.
    """

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(
            path,
            problem,
            "the decision ledger is not recreated automatically, because its history would be "
            "lost and hours already decided would be decided again: stop the controller, then "
            f"restore the file from a backup, or move it aside deliberately (`mv {path} "
            f"{path}.old`) to start a new, empty history",
        )


class PortBindError(RtpBatteryError):
    """A TCP port could not be listened on: outside 0..65535, already in use, or not permitted.

    Raised instead of the bare OSError/OverflowError so the CLI prints one line (which server,
    which address, what to do) rather than a traceback.
    """

    def __init__(self, what: str, host: str, port: int, problem: str) -> None:
        super().__init__(f"{what}: cannot listen on {host}:{port}: {problem}")
        self.what = what
        self.host = host
        self.port = port
        self.problem = problem

    @classmethod
    def from_os_error(
        cls, what: str, host: str, port: int, error: OSError | OverflowError
    ) -> PortBindError:
        """Translate the error `socket.bind` raised into a message that says what to do."""
        import errno

        if isinstance(error, OverflowError):
            problem = "the port must be 0..65535 (0 picks a free port)"
        elif error.errno == errno.EADDRINUSE:
            problem = (
                "the port is already in use by another process; stop that process or choose "
                "another port (0 picks a free port)"
            )
        elif error.errno == errno.EACCES:
            problem = "permission denied (ports below 1024 need root); choose a port above 1024"
        elif error.errno == errno.EADDRNOTAVAIL:
            problem = "that address is not on this machine; check the host name or IP"
        else:
            problem = f"{error.strerror or error}; check the host and port"
        return cls(what, host, port, problem)


class ReplayRangeError(RtpBatteryError, ValueError):
    """The prices and day-ahead prices given to a replay do not both cover the days asked for
    (too short an overlap, or a --start outside it).

    The message names both files' ranges and the days that would work; `overlap_utc` is the
    UTC [start, end) of the decided hours both cover (None when they do not overlap at all).
    """

    def __init__(self, message: str, overlap_utc: tuple[int, int] | None) -> None:
        super().__init__(message)
        self.overlap_utc = overlap_utc
