"""Green Button downloads (an owner's interval usage) read into the home's load series.

ComEd, like most US utilities, lets an owner download the meter's interval usage as Green Button
data: the NAESB ESPI Atom XML ("Download My Data") or the CSV export (Opower's layout, used by
ComEd/Exelon). Both become a HomeEnergy checked as strictly as our own load CSV: one interval
length, contiguous, no disagreeing duplicates; a missing interval is an error, never filled.

The meter knows only net flows: energy delivered to the home (ESPI flowDirection 1, USAGE or
IMPORT) becomes `load_kwh`, energy received from it (flowDirection 19, EXPORT) `pv_kwh` — the
PV surplus; the battery model uses only load − PV, the meter's net, so that is exact for it.

A DOCTYPE is refused before ElementTree parses XML (entity expansion; Green Button files never
need one). CSV times are Chicago wall clock: a fall-back day's 01:xx starts appear twice (first
the earlier instant, fold 0, then fold 1); a spring-forward 02:xx does not exist and is refused.
"""

from __future__ import annotations

import csv
import io
import itertools
import re
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Iterator
from datetime import datetime
from decimal import Decimal, DecimalException
from typing import Generic, NamedTuple, NoReturn, TypeVar

import numpy as np

from controller.core.errors import HomeEnergyFileError
from controller.core.home_energy import POWER_LIMIT_KW, HomeEnergy
from controller.core.prices import BYTE_ORDER_MARK, clipped
from controller.core.timestamps import CHICAGO, HOUR_S, format_iso_utc

__all__ = ["is_green_button", "parse_espi_xml", "parse_green_button", "parse_green_button_csv"]

_ATOM = "{http://www.w3.org/2005/Atom}"
_ESPI = "{http://naesb.org/espi}"
_FLOWS = {"1": False, "19": True}
"""flowDirection → received? (1 forward: delivered to the home; 19 reverse: received from it)."""
_REGISTER_READS = {"1": "bulkQuantity", "2": "continuousCumulative", "3": "cumulative"}
_LOAD_COLUMNS = ("USAGE", "USAGE (KWH)", "IMPORT (KWH)")
_PV_COLUMN = "EXPORT (KWH)"
_W = TypeVar("_W")


class _Problem(Exception, Generic[_W]):
    """A problem found at `where` (a CSV line, an XML element): its caller adds the file."""

    def __init__(self, problem: str, where: _W | None = None) -> None:
        super().__init__(problem)
        self.where = where


def parse_green_button(text: str, path: str) -> HomeEnergy:
    """A Green Button download, XML or CSV (told apart by its first character)."""
    if text.removeprefix(BYTE_ORDER_MARK).lstrip().startswith("<"):
        return parse_espi_xml(text, path)
    return parse_green_button_csv(text, path)


def is_green_button(text: str) -> bool:
    """True for XML, or a CSV with a DATE and START TIME header row in its first 30 lines."""
    body = text.removeprefix(BYTE_ORDER_MARK).lstrip()
    head = body[:20_000].splitlines()[:30]
    return body.startswith("<") or any(map(_is_csv_header, csv.reader(head)))


def _describe(start_utc: int) -> str:
    local = datetime.fromtimestamp(start_utc, CHICAGO)
    return f"{format_iso_utc(start_utc)} ({local:%Y-%m-%d %H:%M %Z} Chicago)"


def _series(path: str, interval_s: int, points: list[tuple[int, float, float, _W]]) -> HomeEnergy:
    """The series of ascending unique (start, load, pv, where) points, or _Problem at one."""
    loads = np.array([point[1] for point in points], dtype=np.float64)
    pvs = np.array([point[2] for point in points], dtype=np.float64)
    name = path.rsplit("/", 1)[-1].rsplit(".", 1)[0]
    try:
        energy = HomeEnergy(points[0][0], interval_s, loads, pvs, name=name, source=path)
    except ValueError as error:
        raise _Problem(f"{error}; download the 15-minute or hourly usage", points[0][3]) from None
    for (before, *_), (start, _, _, where) in itertools.pairwise(points):
        step, first = start - before, _describe(before + interval_s)
        if step > interval_s and step % interval_s == 0:
            missing = step // interval_s - 1
            last = "" if missing == 1 else f" … {_describe(start - interval_s)}"
            problem = f"{missing} interval(s) missing: {first}{last}; the series must be complete"
            raise _Problem(f"{problem}: download those days again", where)
        if step != interval_s:
            problem = f"{step} s after {_describe(before)}, not {interval_s} s"
            raise _Problem(f"{problem}: intervals overlap or are of mixed length", where)
    limit_kwh = POWER_LIMIT_KW * interval_s / HOUR_S
    for start, load, pv, where in points:
        if max(load, pv) > limit_kwh:
            problem = f"{max(load, pv)} kWh from {_describe(start)} is over {POWER_LIMIT_KW:.0f} kW"
            raise _Problem(f"{problem}: a unit error (Wh read as kWh?), not a home", where)
    return energy


class _Reading(NamedTuple):
    start_utc: int
    duration_s: int
    kwh: float
    received: bool
    element: ET.Element


class _Espi:
    """The parsed feed, with what its errors need: the path and each element's line."""

    def __init__(self, text: str, path: str) -> None:
        self.path = path
        self.body = text.removeprefix(BYTE_ORDER_MARK).lstrip()
        self.skipped_lines = text[: len(text) - len(self.body)].count("\n")
        doctype = self.body.find("<!DOCTYPE")
        if doctype >= 0:
            line = self.skipped_lines + self.body.count("\n", 0, doctype) + 1
            problem = "a DOCTYPE, refused: Green Button files never need one, and it can carry"
            self.fail(f"{problem} entity-expansion attacks; download the file again", line)
        try:
            self.root = ET.fromstring(self.body)
        except ET.ParseError as error:
            line = self.skipped_lines + error.position[0]
            self.fail(f"not well-formed XML ({error}); download the file again", line)
        if self.root.tag != f"{_ATOM}feed":
            self.fail(f"root element {self.root.tag} is not an Atom feed: not a Green Button file")

    def fail(self, problem: str, where: ET.Element | int | None = None) -> NoReturn:
        """Raise HomeEnergyFileError at `where` (an element, a line or nowhere)."""
        line = self.line(where) if isinstance(where, ET.Element) else where
        raise HomeEnergyFileError(self.path, line, problem)

    def line(self, element: ET.Element) -> int | None:
        """The element's line: its start tag among those of its name, in document order
        (None when the text holds more or fewer such tags than the tree, e.g. in comments)."""
        same = list(self.root.iter(element.tag))
        index = next(i for i, other in enumerate(same) if other is element)
        local = re.escape(element.tag.rpartition("}")[2])
        offsets = [m.start() for m in re.finditer(rf"<(?:[\w.-]+:)?{local}[\s/>]", self.body)]
        if len(offsets) != len(same):
            return None
        return self.skipped_lines + self.body.count("\n", 0, offsets[index]) + 1

    def resources(self, kind: str) -> list[tuple[ET.Element, ET.Element]]:
        """(entry, resource) of every ESPI resource of this kind in the entries' content."""
        found = []
        for entry in self.root.iterfind(f"{_ATOM}entry"):
            for content in entry.iterfind(f"{_ATOM}content"):
                found += [(entry, resource) for resource in content.iterfind(f"{_ESPI}{kind}")]
        return found


def _links(entry: ET.Element, rel: str) -> list[str]:
    links = entry.iterfind(f"{_ATOM}link")
    return [link.get("href", "").strip().rstrip("/") for link in links if link.get("rel") == rel]


def _field(parent: ET.Element | None, name: str) -> str:
    return "" if parent is None else (parent.findtext(f"{_ESPI}{name}") or "").strip()


def _integer(
    doc: _Espi, parent: ET.Element | None, name: str, where: ET.Element, default: str = ""
) -> int:
    text = _field(parent, name) or default
    try:
        return int(text)
    except ValueError:
        doc.fail(f"{name} {clipped(text)} is not an integer", where)


def parse_espi_xml(text: str, path: str) -> HomeEnergy:
    """Parse a Green Button ESPI feed; delivered energy → load_kwh, received → pv_kwh.

    A block's ReadingType is found the ESPI way (block `up` → MeterReading `self`, its
    `related` → ReadingType `self`), or is the file's only ReadingType when it has one.
    """
    doc = _Espi(text, path)
    types = doc.resources("ReadingType")
    if not types:
        doc.fail("no ReadingType: the unit of the readings is unknown; download the file again")
    by_href = {href: element for entry, element in types for href in _links(entry, "self")}
    meters = {
        href: entry for entry, _ in doc.resources("MeterReading") for href in _links(entry, "self")
    }
    blocks = doc.resources("IntervalBlock")
    if not blocks:
        doc.fail("no IntervalBlock: download the interval usage (Green Button Download My Data)")
    readings: list[_Reading] = []
    for entry, block in blocks:
        reading_type = types[0][1] if len(types) == 1 else _type_of(doc, entry, meters, by_href)
        readings += _readings(doc, block, *_scale(doc, reading_type))
    try:
        return _series(path, *_merge(doc, readings))
    except _Problem as problem:
        doc.fail(str(problem), problem.where)


def _scale(doc: _Espi, reading_type: ET.Element) -> tuple[int, bool]:
    """(powerOfTenMultiplier, received?) of a ReadingType of interval energy in Wh."""
    uom, accumulation = _field(reading_type, "uom"), _field(reading_type, "accumulationBehaviour")
    direction = _field(reading_type, "flowDirection") or "1"
    if uom != "72":
        problem = f"uom {clipped(uom)} is not 72 (Wh): only electric energy can be a home's load"
    elif accumulation in _REGISTER_READS:
        problem = f"holds {_REGISTER_READS[accumulation]} register reads, not interval energy"
    elif direction not in _FLOWS:
        problem = f"flowDirection {clipped(direction)} is neither 1 (delivered) nor 19 (received)"
    else:
        power = _integer(doc, reading_type, "powerOfTenMultiplier", reading_type, "0")
        return power, _FLOWS[direction]
    doc.fail(f"ReadingType {problem}; download the electricity interval usage", reading_type)


def _type_of(
    doc: _Espi, entry: ET.Element, meters: dict[str, ET.Element], types: dict[str, ET.Element]
) -> ET.Element:
    """The ESPI way: the block's `up` link → its MeterReading → that one's ReadingType."""
    links = _links(entry, "up") + _links(entry, "self")
    ups = list(dict.fromkeys(href.split("/IntervalBlock")[0] for href in links))
    meter = next((meters[href] for href in ups if href in meters), None)
    if meter is None:
        shown = ", ".join(ups) if len(", ".join(ups)) < 70 else "…" + ", ".join(ups)[-69:]
        problem = f"IntervalBlock links up to {shown}, no MeterReading's self link"
        doc.fail(f"{problem}: the file is incomplete; download it again", entry)
    found = next((types[href] for href in _links(meter, "related") if href in types), None)
    if found is None:
        doc.fail("MeterReading entry links to no ReadingType of the file", meter)
    return found


def _readings(doc: _Espi, block: ET.Element, power: int, received: bool) -> Iterator[_Reading]:
    for reading in block.iterfind(f"{_ESPI}IntervalReading"):
        period = reading.find(f"{_ESPI}timePeriod")
        duration_s = _integer(doc, period, "duration", reading)
        start_utc = _integer(doc, period, "start", reading)
        if not 0 <= start_utc < 1 << 36:  # 1970 … 4147: beyond, not a time datetime can show
            doc.fail(f"start {start_utc} is not a time in seconds since 1970", reading)
        text = _field(reading, "value")
        try:
            value = Decimal(text)
            kwh = float(value.scaleb(power - 3))  # value × 10^power Wh, exact until here
        except (DecimalException, OverflowError):  # a crafted exponent (1e99999999)
            value, kwh = Decimal(-1), -1.0
        if not value.is_finite() or value < 0 or not np.isfinite(kwh):
            doc.fail(f"IntervalReading value {clipped(text)} is not a number ≥ 0", reading)
        yield _Reading(start_utc, duration_s, kwh, received, reading)


def _merge(
    doc: _Espi, readings: list[_Reading]
) -> tuple[int, list[tuple[int, float, float, ET.Element]]]:
    """The interval and the points of the blocks' readings: one interval length, each
    interval once per direction (a repeat must agree), received energy for every interval
    when the file has any."""
    if not readings:
        doc.fail("no IntervalReading in the IntervalBlocks: the download holds no usage")
    interval_s = readings[0].duration_s
    flows: tuple[dict[int, _Reading], dict[int, _Reading]] = ({}, {})
    for reading in readings:
        if reading.duration_s != interval_s:
            problem = f"readings of {interval_s} s and of {reading.duration_s} s"
            doc.fail(f"{problem}: download one interval length", reading.element)
        kept = flows[reading.received].setdefault(reading.start_utc, reading)
        if kept.kwh != reading.kwh:
            problem = f"{kept.kwh} and {reading.kwh} kWh for {_describe(reading.start_utc)}"
            doc.fail(f"{problem}: which is right? Download the file again", reading.element)
    delivered, received = flows
    if not delivered:
        doc.fail("no delivered energy (flowDirection 1): the file holds no consumption")
    if received and received.keys() != delivered.keys():
        start = min(received.keys() ^ delivered.keys())
        which = "received" if start in delivered else "delivered"
        other = (delivered.get(start) or received[start]).element  # the reading without a pair
        doc.fail(f"no {which} energy for the interval starting {_describe(start)}", other)
    return interval_s, [
        (start, reading.kwh, received[start].kwh if received else 0.0, reading.element)
        for start, reading in sorted(delivered.items())
    ]


class _Columns(NamedTuple):
    names: tuple[str, ...]
    date: int
    start: int
    load: int
    pv: int | None
    units: int | None


def _is_csv_header(row: list[str]) -> bool:
    return {"DATE", "START TIME"} <= {field.strip().upper() for field in row}


def parse_green_button_csv(text: str, path: str) -> HomeEnergy:
    """Parse a utility's Green Button CSV export (Chicago wall clock); problems name the line."""
    rows = _csv_rows(text, path)
    header = next((index for index, (_, row) in enumerate(rows) if _is_csv_header(row)), None)
    if header is None:
        like = "TYPE,DATE,START TIME,END TIME,USAGE,UNITS,COST,NOTES: not a Green Button CSV"
        raise HomeEnergyFileError(path, None, f"no header row like {like} export")
    columns = _columns(*rows[header], path)
    seen: set[datetime] = set()
    points: list[tuple[int, float, float, int]] = []
    try:
        for line, row in rows[header + 1 :]:
            if any(field.strip() for field in row):
                points.append((*_csv_point(row, columns, seen, line), line))
        if len(points) < 2:
            raise _Problem("need at least two intervals to know their length")
        for before, point in itertools.pairwise(points):
            if point[0] <= before[0]:
                problem = f"starts {_describe(point[0])}, not after the row before"
                raise _Problem(f"{problem}: rows out of order, or a duplicate", point[3])
        steps = Counter(after[0] - before[0] for before, after in itertools.pairwise(points))
        return _series(path, steps.most_common(1)[0][0], points)  # the usual step: the interval
    except _Problem as problem:
        raise HomeEnergyFileError(path, problem.where, str(problem)) from None


def _csv_rows(text: str, path: str) -> list[tuple[int, list[str]]]:
    """(first line, fields) of every row; a quoted field may span lines."""
    reader = csv.reader(io.StringIO(text.removeprefix(BYTE_ORDER_MARK), newline=""))
    rows, line = [], 1
    try:
        for row in reader:
            rows.append((line, row))
            line = reader.line_num + 1
    except csv.Error as error:
        raise HomeEnergyFileError(path, reader.line_num, f"not a readable CSV: {error}") from None
    return rows


def _columns(line: int, row: list[str], path: str) -> _Columns:
    names = tuple(field.strip().upper() for field in row)
    load = next((names.index(name) for name in _LOAD_COLUMNS if name in names), None)
    if load is None:
        raise HomeEnergyFileError(
            path, line, f"no USAGE (or IMPORT (kWh)) column in header {clipped(','.join(row))}"
        )
    pv = names.index(_PV_COLUMN) if _PV_COLUMN in names else None
    units = names.index("UNITS") if "UNITS" in names else None
    return _Columns(names, names.index("DATE"), names.index("START TIME"), load, pv, units)


def _csv_point(
    row: list[str], columns: _Columns, seen: set[datetime], line: int
) -> tuple[int, float, float]:
    width = 1 + max(index for index in columns[1:] if index is not None)
    if len(row) < width:
        raise _Problem(f"{len(row)} fields, need {width}: {clipped(','.join(row))}", line)
    if columns.units is not None and row[columns.units].strip().lower() != "kwh":
        problem = f"UNITS {clipped(row[columns.units].strip())} is not kWh: only electric energy"
        raise _Problem(f"{problem} can be a home's load; export the electricity usage", line)
    start_utc = _local_start(row[columns.date].strip(), row[columns.start].strip(), seen, line)
    pv = 0.0 if columns.pv is None else _kwh(row, columns.pv, columns, line)
    return start_utc, _kwh(row, columns.load, columns, line), pv


def _kwh(row: list[str], column: int, columns: _Columns, line: int) -> float:
    text = row[column].strip()
    try:
        value = float(text)
    except ValueError:
        value = -1.0
    if not np.isfinite(value) or value < 0:
        raise _Problem(f"{columns.names[column]} {clipped(text)} is not a number ≥ 0", line)
    return value


def _local_start(day: str, clock: str, seen: set[datetime], line: int) -> int:
    """The UTC instant of a Chicago wall-clock start; an ambiguous one (fall back) is the
    earlier instant the first time the file names it, the later one the second time."""
    try:
        wall = datetime.strptime(f"{day} {clock}", "%Y-%m-%d %H:%M")
    except ValueError:
        raise _Problem(
            f"DATE {clipped(day)} START TIME {clipped(clock)} is not YYYY-MM-DD HH:MM", line
        ) from None
    local = wall.replace(tzinfo=CHICAGO)
    try:
        round_trip = datetime.fromtimestamp(local.timestamp(), CHICAGO).replace(tzinfo=None)
    except (OverflowError, ValueError, OSError):  # 9999-12-31 23:00 Chicago is year 10000 UTC
        raise _Problem(f"DATE {clipped(day)} is outside the years a meter reads", line) from None
    if round_trip != wall:
        problem = f"{day} {clock} does not exist in Chicago (its clocks jump from 02:00 to 03:00)"
        raise _Problem(f"{problem}: the times are not Chicago's, or the row is corrupt", line)
    later = local.replace(fold=1)
    if later.utcoffset() != local.utcoffset():
        if wall in seen:
            return int(later.timestamp())
        seen.add(wall)
    return int(local.timestamp())
