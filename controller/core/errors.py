"""Errors the pure core raises: bad price data, whatever its source.

They live here so that `controller.core` imports nothing of the project outside itself;
`controller/errors.py` re-exports them beside the errors of the outer layers (see
docs/ARCHITECTURE.md). Messages always say what to do next.
"""

from __future__ import annotations

__all__ = [
    "HomeEnergyCoverageError",
    "HomeEnergyFileError",
    "InputFileError",
    "PriceFeedEmpty",
    "PriceFeedError",
    "PriceFeedMalformed",
    "PriceFeedUnavailable",
    "PriceFileError",
    "PriceGapError",
    "PriceSeriesTooShortError",
    "RtpBatteryError",
]


class RtpBatteryError(Exception):
    """Base class of every error this project raises on purpose."""


class InputFileError(RtpBatteryError, ValueError):
    """A file of outside data is unreadable; the message is `path[:line]: problem`."""

    def __init__(self, path: str, line: int | None, problem: str) -> None:
        where = f"{path}:{line}" if line is not None else path
        super().__init__(f"{where}: {problem}")
        self.path = path
        self.line = line
        self.problem = problem


class PriceFileError(InputFileError):
    """A price CSV is unreadable: wrong header, bad row, unordered or duplicate hours, NaN."""


class PriceGapError(RtpBatteryError, ValueError):
    """A price series has missing hours where a gap-free series is required."""


class PriceSeriesTooShortError(PriceFileError):
    """A valid price file has fewer hours than a use needs (observation history + decided hours).

    A subclass of PriceFileError so callers that report bad price files report this one too;
    `hours_found` and `hours_needed` let a caller say how much more to fetch.
    """

    def __init__(self, path: str, hours_found: int, hours_needed: int, problem: str) -> None:
        super().__init__(path, None, problem)
        self.hours_found = hours_found
        self.hours_needed = hours_needed


class PriceFeedError(RtpBatteryError):
    """Base of every ComEd (or ComEd-compatible) API failure; names the requested range."""

    kind = "error"

    def __init__(self, message: str, requested_range: str = "") -> None:
        text = f"{message} (range {requested_range})" if requested_range else message
        super().__init__(text)
        self.requested_range = requested_range


class PriceFeedUnavailable(PriceFeedError):
    """The API could not be reached, timed out or answered HTTP 5xx: worth retrying later."""

    kind = "unavailable"


class PriceFeedMalformed(PriceFeedError):
    """The API answered, but the body is not a valid price feed (HTML, bad JSON, bad rows)."""

    kind = "malformed"


class PriceFeedEmpty(PriceFeedError):
    """The API answered with no prices for a range that should have some."""

    kind = "empty"


class HomeEnergyFileError(InputFileError):
    """A load / PV file (ours or a Green Button download) is unreadable; names file and line."""


class HomeEnergyCoverageError(RtpBatteryError, ValueError):
    """The home's load series does not cover the steps a use needs (it never fills a gap)."""
