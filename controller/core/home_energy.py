"""The home's own energy: load (and rooftop PV) per metered interval, and its CSV form.

CSV format (docs/HOME.md): header `interval_end_utc,load_kwh[,pv_kwh]`, ISO 8601 UTC, one row per
interval, ascending, every interval the same length — 5, 10, 15, 20, 30 minutes or an hour (a
smart meter's 30-minute reads, the simulator's 5-minute household). A row stamps the *end* of
its interval, as a meter read and ComEd's prints do. Energies are kWh in the interval, ≥ 0.
A missing interval is an error, never filled: a battery planned on invented load would promise
savings the home cannot give. A Green Button download converts to this format
(green_button.py); the simulator writes a synthetic household in it. A PV-only file
(`interval_end_utc,pv_kwh`, e.g. from PVWatts) reads as zero load.

The battery sees only the *net* load (load − PV) of each of its steps (home.py). A step longer
than the interval sums whole intervals; a step shorter than it gets an equal share of its
interval (the interval's mean power: the meter knows nothing finer).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from controller.core.errors import HomeEnergyCoverageError, HomeEnergyFileError
from controller.core.prices import BYTE_ORDER_MARK, clipped
from controller.core.timestamps import HOUR_S, format_iso_utc, parse_iso_utc

__all__ = [
    "HOME_CSV_HEADER",
    "POWER_LIMIT_KW",
    "CombinedEnergy",
    "HomeEnergy",
    "NetLoad",
    "format_home_csv",
    "parse_home_csv",
    "require_reads_every",
]

HOME_CSV_HEADER = ("interval_end_utc", "load_kwh")
_HEADER_WITH_PV = (*HOME_CSV_HEADER, "pv_kwh")
_PV_ONLY_HEADER = ("interval_end_utc", "pv_kwh")
POWER_LIMIT_KW = 200.0
"""Mean power above which a row is refused as corrupt: a 400 A residential service at 240 V
is 96 kW; anything above 200 kW is a unit error (Wh read as kWh), not a home."""
_INTERVALS_S = (300, 600, 900, 1200, 1800, 3600)


@dataclass(frozen=True)
class HomeEnergy:
    """Contiguous metered intervals of `interval_s` seconds from `start_utc` (an interval's
    start), with the home's load and PV energy in each."""

    start_utc: int
    interval_s: int
    load_kwh: NDArray[np.float64]
    pv_kwh: NDArray[np.float64]
    name: str = ""
    source: str = ""

    def __post_init__(self) -> None:
        if self.interval_s not in _INTERVALS_S:
            raise ValueError(
                f"a metered interval of {self.interval_s} s is not one of 5, 10, 15, 20, 30 "
                "minutes or an hour"
            )
        if self.start_utc % self.interval_s:
            raise ValueError(f"interval start {format_iso_utc(self.start_utc)} is off the grid")
        if self.load_kwh.shape != self.pv_kwh.shape or self.load_kwh.ndim != 1:
            raise ValueError("load and PV need one value per interval")
        if not (np.isfinite(self.load_kwh).all() and np.isfinite(self.pv_kwh).all()):
            raise ValueError("load and PV must be finite (a gap is an error, never NaN)")

    def __len__(self) -> int:
        return int(self.load_kwh.shape[0])

    @property
    def end_utc(self) -> int:
        """End of the last interval."""
        return self.start_utc + len(self) * self.interval_s

    @property
    def span_utc(self) -> tuple[int, int]:
        """[start, end) of the metered intervals."""
        return self.start_utc, self.end_utc

    @property
    def has_pv(self) -> bool:
        """True when any interval has PV energy."""
        return bool(self.pv_kwh.any())

    def net_kwh(self, start_utc: int, n_steps: int, step_s: int) -> NDArray[np.float64]:
        """Net load (load − PV) of each of `n_steps` steps of `step_s` seconds from `start_utc`.

        Raises HomeEnergyCoverageError when the series does not cover them all.
        """
        return self._per_step(self.load_kwh - self.pv_kwh, start_utc, n_steps, step_s)

    def energy_kwh(
        self, start_utc: int, n_steps: int, step_s: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(load, PV) of each step apart — what a meter reports (the simulated Powerwall's
        5-minute reads); `net_kwh` is their difference taken per interval."""
        return (
            self._per_step(self.load_kwh, start_utc, n_steps, step_s),
            self._per_step(self.pv_kwh, start_utc, n_steps, step_s),
        )

    def _per_step(
        self, values: NDArray[np.float64], start_utc: int, n_steps: int, step_s: int
    ) -> NDArray[np.float64]:
        end_utc = start_utc + n_steps * step_s
        if start_utc < self.start_utc or end_utc > self.end_utc:
            raise HomeEnergyCoverageError(
                f"the home's load {self.source or self.name} covers "
                f"{format_iso_utc(self.start_utc)} … {format_iso_utc(self.end_utc)}, but "
                f"{format_iso_utc(start_utc)} … {format_iso_utc(end_utc)} is needed; give a "
                "load file that covers the prices' range (or cut the prices with --start/--end)"
            )
        net = values
        first = (start_utc - self.start_utc) // self.interval_s
        if step_s >= self.interval_s:
            return self._summed(net, start_utc, first, n_steps, step_s)
        if self.interval_s % step_s:
            raise ValueError(f"a {step_s} s step does not divide the {self.interval_s} s interval")
        shares = self.interval_s // step_s
        offset = (start_utc - self.start_utc) // step_s
        per_step = np.repeat(net, shares) / shares
        return np.asarray(per_step[offset : offset + n_steps])

    def _summed(
        self, net: NDArray[np.float64], start_utc: int, first: int, n_steps: int, step_s: int
    ) -> NDArray[np.float64]:
        if step_s % self.interval_s or (start_utc - self.start_utc) % self.interval_s:
            raise ValueError(f"a {step_s} s step is not whole {self.interval_s} s intervals")
        per = step_s // self.interval_s
        block = net[first : first + n_steps * per]
        return np.asarray(block.reshape(n_steps, per).sum(axis=1))

    def between(self, start_utc: int, end_utc: int) -> HomeEnergy:
        """The intervals inside [start_utc, end_utc) (clamped to the series)."""
        first = max(0, math.ceil((start_utc - self.start_utc) / self.interval_s))
        last = min(len(self), (end_utc - self.start_utc) // self.interval_s)
        last = max(first, last)
        return HomeEnergy(
            self.start_utc + first * self.interval_s,
            self.interval_s,
            self.load_kwh[first:last],
            self.pv_kwh[first:last],
            self.name,
            self.source,
        )

    def total_kwh(self) -> tuple[float, float]:
        """(load, PV) over the whole series."""
        return float(self.load_kwh.sum()), float(self.pv_kwh.sum())


class NetLoad(Protocol):
    """Anything that gives the home's net load per step: one series, or load and PV apart."""

    def net_kwh(self, start_utc: int, n_steps: int, step_s: int) -> NDArray[np.float64]:
        """Net load (load − PV) of each step."""
        ...

    @property
    def span_utc(self) -> tuple[int, int]:
        """[start, end) of what it covers."""
        ...

    @property
    def interval_s(self) -> int:
        """The longest metered interval behind it (a step shorter than it sees its share)."""
        ...


@dataclass(frozen=True)
class CombinedEnergy:
    """The load of one file and the PV of another (each at its own interval length)."""

    load: HomeEnergy
    pv: HomeEnergy

    @property
    def interval_s(self) -> int:
        """The longer of the two files' intervals."""
        return max(self.load.interval_s, self.pv.interval_s)

    @property
    def span_utc(self) -> tuple[int, int]:
        """Where both cover."""
        return max(self.load.start_utc, self.pv.start_utc), min(self.load.end_utc, self.pv.end_utc)

    def net_kwh(self, start_utc: int, n_steps: int, step_s: int) -> NDArray[np.float64]:
        """Load − PV of each step, each series split or summed to the step on its own."""
        return self.load.net_kwh(start_utc, n_steps, step_s) + self.pv.net_kwh(
            start_utc, n_steps, step_s
        )


def require_reads_every(load: NetLoad, step_s: int, what: str) -> None:
    """Refuse a load whose intervals are longer than the steps of `what` (a policy reading
    the last steps' load, or a meter reading every step): a step would see its interval's
    later load — split evenly — before it happens."""
    if load.interval_s > step_s:
        raise ValueError(
            f"{what} reads the home's load every {step_s // 60} minutes, but the load file has "
            f"{load.interval_s // 60}-minute intervals: its later load would be seen before it "
            "happens; give 5-minute meter reads (the synthetic household has them)"
        )


def parse_home_csv(text: str, path: str = "<load>") -> HomeEnergy:
    """Parse the load CSV; every problem is a HomeEnergyFileError naming file and line."""
    text = text.removeprefix(BYTE_ORDER_MARK)
    try:
        rows = [row for row in csv.reader(io.StringIO(text, newline="")) if row]
    except csv.Error as error:
        raise HomeEnergyFileError(path, None, f"not a readable CSV: {error}") from None
    expected = f"{','.join(HOME_CSV_HEADER)}[,pv_kwh] (or interval_end_utc,pv_kwh)"
    if not rows:
        raise HomeEnergyFileError(path, None, f"file is empty; expected header {expected}")
    header = tuple(field.strip() for field in rows[0])
    if header not in (HOME_CSV_HEADER, _HEADER_WITH_PV, _PV_ONLY_HEADER):
        raise HomeEnergyFileError(path, 1, f"header {clipped(','.join(header))} is not {expected}")
    if len(rows) < 3:
        raise HomeEnergyFileError(path, None, "need at least two intervals to know their length")
    ends, loads, pvs = [], [], []
    pv_only = header == _PV_ONLY_HEADER
    for line, row in enumerate(rows[1:], start=2):
        end, load, pv = _parse_row(row, path, line, header[1:])
        ends.append(end)
        loads.append(0.0 if pv_only else load)
        pvs.append(load if pv_only else pv)
    interval_s = ends[1] - ends[0]
    if interval_s <= 0:
        _check_spacing(ends, interval_s, path)  # says "not ascending" at the line
    if interval_s not in _INTERVALS_S:
        raise HomeEnergyFileError(
            path, 3, f"intervals of {interval_s} s; use 5, 10, 15, 20, 30 minutes or an hour"
        )
    if ends[0] % interval_s:
        raise HomeEnergyFileError(
            path,
            2,
            f"intervals of {interval_s // 60} minutes must end on the clock's "
            f"{interval_s // 60}-minute marks (an interval ending :15 is not a 30-minute read)",
        )
    _check_spacing(ends, interval_s, path)
    _check_power(loads, pvs, interval_s, path)
    name = path.rsplit("/", 1)[-1].removesuffix(".csv")
    return HomeEnergy(
        ends[0] - interval_s, interval_s, np.array(loads), np.array(pvs), name=name, source=path
    )


def _parse_row(
    row: list[str], path: str, line: int, names: tuple[str, ...]
) -> tuple[int, float, float]:
    width = len(names) + 1
    if len(row) != width:
        raise HomeEnergyFileError(
            path, line, f"expected {width} fields, found {len(row)}: {clipped(','.join(row))}"
        )
    try:
        end = parse_iso_utc(row[0])
    except ValueError as error:
        raise HomeEnergyFileError(path, line, f"bad interval_end_utc: {error}") from None
    values = []
    for name, field in zip(names, row[1:], strict=True):
        try:
            value = float(field)
        except ValueError:
            raise HomeEnergyFileError(
                path, line, f"{name} {clipped(field)!r} is not a number"
            ) from None
        if not math.isfinite(value) or value < 0:
            raise HomeEnergyFileError(path, line, f"{name} must be a finite number ≥ 0")
        values.append(value)
    return end, values[0], values[1] if len(values) > 1 else 0.0


def _check_spacing(ends: list[int], interval_s: int, path: str) -> None:
    """Rows going back in time are reported first (a swapped pair also looks like a gap,
    and "export the missing days" would be the wrong advice), then the first gap."""
    steps = [(index + 2, ends[index] - ends[index - 1]) for index in range(1, len(ends))]
    for line, step in steps:
        if step <= 0:
            raise HomeEnergyFileError(
                path, line, "rows not ascending (or a duplicate interval); sort by interval_end_utc"
            )
    for line, step in steps:
        if step != interval_s:
            missing = step // interval_s - 1 if step % interval_s == 0 else "some"
            raise HomeEnergyFileError(
                path,
                line,
                f"{missing} interval(s) missing before {format_iso_utc(ends[line - 2])} (or "
                "intervals of mixed length); the load series must be complete: export the "
                "missing days again",
            )


def _check_power(loads: list[float], pvs: list[float], interval_s: int, path: str) -> None:
    limit_kwh = POWER_LIMIT_KW * interval_s / HOUR_S
    for index, (load, pv) in enumerate(zip(loads, pvs, strict=True)):
        if load > limit_kwh or pv > limit_kwh:
            raise HomeEnergyFileError(
                path,
                index + 2,
                f"{max(load, pv)} kWh in {interval_s // 60} minutes is above "
                f"{POWER_LIMIT_KW:.0f} kW: is the file in Wh? (the format is kWh)",
            )


def format_home_csv(energy: HomeEnergy, decimals: int = 6) -> str:
    """The load CSV (PV column only when the series has PV)."""
    header = _HEADER_WITH_PV if energy.has_pv else HOME_CSV_HEADER
    lines = [",".join(header)]
    for index in range(len(energy)):
        end = format_iso_utc(energy.start_utc + (index + 1) * energy.interval_s)
        values = [energy.load_kwh[index]] + ([energy.pv_kwh[index]] if energy.has_pv else [])
        lines.append(",".join([end, *(_number(v, decimals) for v in values)]))
    return "\n".join(lines) + "\n"


def _number(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}".rstrip("0").rstrip(".")
    return text if text not in ("", "-0") else "0"
