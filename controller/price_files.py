"""Price CSV files on disk: load with validation, save atomically, fingerprint."""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from collections.abc import Sequence
from pathlib import Path

from controller.core.prices import (
    BYTE_ORDER_MARK,
    HourlyPriceSeries,
    format_price_csv,
    parse_price_csv,
)
from controller.core.print_series import (
    PrintSeries,
    format_print_csv,
    is_print_csv,
    parse_print_csv,
)
from controller.core.prints import PricePoint
from controller.core.timestamps import format_iso_utc
from controller.errors import PriceFileError

__all__ = [
    "atomic_write_text",
    "is_print_file",
    "load_day_ahead_file",
    "load_price_file",
    "load_print_file",
    "price_file_sha256",
    "require_within",
    "save_price_file",
    "save_print_file",
]

RAW_EXPORT = re.compile(r'\s*(\d{10,14}\s*:\s*-?[\d.]|\[\s*\{\s*"millisUTC")')
"""The start of a saved ComEd 5-minute answer: `millisUTC:price` items (format=text, the raw
export `prices import --comed-raw` reads) or its JSON form."""


def load_price_file(path: Path | str) -> HourlyPriceSeries:
    """Read and validate a price CSV (PriceFileError says which line is wrong).

    A 5-minute file (told apart by its header) is accepted wherever an hourly one is: it is
    read as its hourly means, averaged by the same core code as the live daemon's.
    """
    path = Path(path)
    text = _read_text(path)
    if is_print_csv(text):
        return parse_print_csv(text, str(path)).hourly()
    return parse_price_csv(text, str(path))


def load_day_ahead_file(path: Path | str) -> HourlyPriceSeries:
    """Read a day-ahead price file: hourly prices; a 5-minute print file is refused.

    ComEd's day-ahead prices are hourly, so 5-minute prints given as day-ahead prices are
    another file — most often `--prices` and `--day-ahead` swapped — and read as day-ahead
    they would let a policy see the real-time prices a day early.
    """
    if is_print_file(path):
        raise PriceFileError(
            str(path),
            1,
            "this holds ComEd's 5-minute prints (header interval_end_utc,…), not hourly "
            "day-ahead prices; were --prices and --day-ahead swapped? Day-ahead prices come "
            "from `rtp-battery prices fetch --day-ahead`",
        )
    return load_price_file(path)


def require_within(
    points: Sequence[PricePoint], moment_utc: float, source: str, option: str
) -> None:
    """Refuse an instant outside the prints' range: a stand-in frozen before the first print
    serves nothing, and one frozen after the last serves prints that only ever grow stale —
    either way the controller idles, with no word of why."""
    first, last = min(points).epoch_s, max(points).epoch_s
    if not first <= moment_utc <= last:
        raise PriceFileError(
            source,
            None,
            f"{option} {format_iso_utc(int(moment_utc))} is outside its prints, "
            f"{format_iso_utc(first)} … {format_iso_utc(last)}; pick an instant within them "
            "(or play the file on the system clock with --shift-to-now)",
        )


def is_print_file(path: Path | str) -> bool:
    """True when the file is a 5-minute price file (by its header); False if unreadable."""
    try:
        with Path(path).open(encoding="utf-8") as handle:
            return is_print_csv(handle.readline())
    except (OSError, UnicodeDecodeError):
        return False  # the loader reports what is wrong with it


def load_print_file(path: Path | str) -> PrintSeries:
    """Read and validate a 5-minute price CSV; an hourly file is refused with what to do."""
    path = Path(path)
    text = _read_text(path)
    if not is_print_csv(text):
        raise PriceFileError(
            str(path),
            1,
            "this needs ComEd's 5-minute prints (header interval_end_utc,price_cents_per_kwh), "
            "not hourly prices; get them with `rtp-battery prices fetch` or "
            "`rtp-battery prices import --comed-raw`",
        )
    return parse_print_csv(text, str(path))


def _read_text(path: Path) -> str:
    """The file's text; a raw ComEd export is refused here, naming the command that reads it."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise PriceFileError(
            str(path), None, "file not found; get ComEd prices with `rtp-battery prices fetch`"
        ) from None
    except UnicodeDecodeError:
        raise PriceFileError(str(path), None, "not UTF-8 text; expected a price CSV") from None
    except IsADirectoryError:
        raise PriceFileError(str(path), None, "is a directory; expected a price CSV") from None
    if RAW_EXPORT.match(text.removeprefix(BYTE_ORDER_MARK)):
        raise PriceFileError(
            str(path),
            1,
            "a raw ComEd export (millisUTC:price items), not a price CSV; convert it with "
            f"`rtp-battery prices import --comed-raw {path} --out DIR`",
        )
    return text


def price_file_sha256(path: Path | str) -> str:
    """sha256 of the file bytes, recorded in model manifests."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def atomic_write_text(path: Path, text: str) -> None:
    """Write via a temp file + rename so readers never see a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, temp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(temp, path)
    except BaseException:
        Path(temp).unlink(missing_ok=True)
        raise


def save_price_file(path: Path, series: HourlyPriceSeries, decimals: int | None = None) -> None:
    """Write a series in the CSV format, atomically.

    `decimals=None` writes every float losslessly; `prices fetch` passes
    `FETCH_PRICE_DECIMALS` (see `controller.core.prices.format_price_cents`).
    """
    atomic_write_text(path, format_price_csv(series, decimals))


def save_print_file(path: Path, series: PrintSeries, decimals: int | None = None) -> None:
    """Write a 5-minute series in its CSV format, atomically."""
    atomic_write_text(path, format_print_csv(series, decimals))
