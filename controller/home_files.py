"""The home's load file on disk: read ours or a Green Button download, save atomically,
fingerprint.

Reading a file is I/O, so it lives outside the pure core, which parses the text
(controller/core/home_energy.py for our CSV, controller/core/green_button.py for the utility's
downloads). An owner can give the download as it came, XML or CSV: it is recognised and read,
and `save_home_file` writes it in our format (docs/HOME.md) for the next run.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from controller.core.green_button import is_green_button, parse_green_button
from controller.core.home_energy import HomeEnergy, format_home_csv, parse_home_csv
from controller.errors import HomeEnergyFileError
from controller.price_files import atomic_write_text

__all__ = ["MAX_HOME_FILE_BYTES", "home_file_sha256", "load_home_file", "save_home_file"]

MAX_HOME_FILE_BYTES = 200 * 1024 * 1024
"""Largest load file read: a year of 15-minute ESPI XML in both directions is about 10 MB, so a
bigger file is not a home's usage (or spans decades) and is refused before it fills memory."""


def load_home_file(path: Path | str) -> HomeEnergy:
    """Read a load file: our CSV, or a Green Button download (ESPI XML or the utility's CSV).

    Every problem is a HomeEnergyFileError naming the file, and the line when there is one.
    """
    path = Path(path)
    text = _read_text(path)
    if is_green_button(text):
        return parse_green_button(text, str(path))
    try:
        return parse_home_csv(text, str(path))
    except HomeEnergyFileError as error:
        if error.line != 1:
            raise
        raise HomeEnergyFileError(
            error.path,
            error.line,
            f"{error.problem}; or give a Green Button download as it came (ESPI XML, or the "
            "utility's CSV with a TYPE,DATE,START TIME,END TIME,USAGE,… header)",
        ) from None


def _read_text(path: Path) -> str:
    where = str(path)
    try:
        with path.open("rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            data = b"" if size > MAX_HOME_FILE_BYTES else handle.read(MAX_HOME_FILE_BYTES + 1)
    except FileNotFoundError:
        raise HomeEnergyFileError(
            where, None, "file not found; give the home's load CSV or its Green Button download"
        ) from None
    except IsADirectoryError:
        raise HomeEnergyFileError(where, None, "is a directory; expected a load file") from None
    except OSError as error:
        raise HomeEnergyFileError(where, None, f"cannot be read: {error.strerror}") from None
    if max(size, len(data)) > MAX_HOME_FILE_BYTES:
        raise HomeEnergyFileError(
            where,
            None,
            f"{max(size, len(data)) / 2**20:,.0f} MiB is over the {MAX_HOME_FILE_BYTES >> 20} MiB "
            "a load file may have (a year of 15-minute usage is about 10 MB); download a "
            "shorter range",
        )
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        line = data.count(b"\n", 0, error.start) + 1
        raise HomeEnergyFileError(
            where,
            line,
            f"not UTF-8 text (byte {error.start:,} is {data[error.start]:#04x}); save the file "
            "as UTF-8, or download it from the utility again",
        ) from None


def save_home_file(energy: HomeEnergy, path: Path | str, decimals: int = 6) -> None:
    """Write the series in our load CSV format, atomically (readers never see half a file).

    Six decimals keep a Green Button file's energy exactly down to the mWh
    (powerOfTenMultiplier −3); pass more for finer readings.
    """
    atomic_write_text(Path(path), format_home_csv(energy, decimals))


def home_file_sha256(path: Path | str) -> str:
    """sha256 of the file's bytes, as recorded beside the results computed from it."""
    with Path(path).open("rb") as handle:
        return hashlib.file_digest(handle, "sha256").hexdigest()
