"""Green Button downloads built in the published layouts, for the tests: the NAESB ESPI Atom
feed (UsagePoint, MeterReading, ReadingType, IntervalBlock entries linked the ESPI way) and the
utilities' CSV export (Opower's preamble and TYPE,DATE,START TIME,… rows in Chicago time)."""

from __future__ import annotations

from dataclasses import dataclass, field

from controller.core.timestamps import parse_iso_utc

ATOM = "http://www.w3.org/2005/Atom"
ESPI = "http://naesb.org/espi"
ROOT = "https://greenbutton.comed.example/DataCustodian/espi/1_1/resource"
USAGE_POINT = f"{ROOT}/RetailCustomer/9b6c7063/UsagePoint/1"
JULY_1_UTC = parse_iso_utc("2024-07-01T05:00:00Z")  # Chicago midnight (CDT)


@dataclass
class EspiFeed:
    """Builds a Green Button feed: one element per line, so each reading has its own line."""

    prefix: str = ""  # "espi:" writes the ESPI elements with a prefix instead of a default ns
    entries: list[str] = field(default_factory=list)

    def _entry(self, self_href: str, up: str, related: list[str], content: str) -> None:
        links = [f'<link rel="self" href="{self_href}"/>', f'<link rel="up" href="{up}"/>']
        links += [f'<link rel="related" href="{href}"/>' for href in related]
        ns = f'xmlns:{self.prefix[:-1]}="{ESPI}"' if self.prefix else f'xmlns="{ESPI}"'
        content = content.replace("<p:", f"<{self.prefix}").replace("</p:", f"</{self.prefix}")
        content = content.replace(" NS", f" {ns}", 1)
        head = f"<entry>\n<id>urn:uuid:{len(self.entries)}</id>\n" + "\n".join(links)
        self.entries.append(f"{head}\n<content>\n{content}\n</content>\n</entry>")

    def usage_point(self) -> EspiFeed:
        self._entry(
            USAGE_POINT,
            f"{ROOT}/RetailCustomer/9b6c7063/UsagePoint",
            [f"{USAGE_POINT}/MeterReading"],
            "<p:UsagePoint NS>\n<p:ServiceCategory><p:kind>0</p:kind></p:ServiceCategory>\n"
            "</p:UsagePoint>",
        )
        return self

    def reading_type(
        self, rid: int, flow: int, power: int, uom: int = 72, accumulation: int = 4
    ) -> EspiFeed:
        fields = {
            "accumulationBehaviour": accumulation,
            "commodity": 1,
            "dataQualifier": 12,
            "flowDirection": flow,
            "intervalLength": 3600,
            "kind": 12,
            "phase": 769,
            "powerOfTenMultiplier": power,
            "timeAttribute": 0,
            "uom": uom,
        }
        body = "\n".join(f"<p:{name}>{value}</p:{name}>" for name, value in fields.items())
        self._entry(
            f"{ROOT}/ReadingType/{rid}",
            f"{ROOT}/ReadingType",
            [],
            f"<p:ReadingType NS>\n{body}\n</p:ReadingType>",
        )
        return self

    def meter_reading(self, mid: int, rid: int) -> EspiFeed:
        meter = f"{USAGE_POINT}/MeterReading/{mid}"
        self._entry(
            meter,
            f"{USAGE_POINT}/MeterReading",
            [f"{meter}/IntervalBlock", f"{ROOT}/ReadingType/{rid}"],
            "<p:MeterReading NS/>",
        )
        return self

    def block(
        self, mid: int, start_utc: int, duration_s: int, values: list[str | None]
    ) -> EspiFeed:
        """An IntervalBlock of MeterReading `mid`: a reading per value (None: no reading)."""
        readings = "\n".join(
            f"<p:IntervalReading><p:timePeriod><p:duration>{duration_s}</p:duration>"
            f"<p:start>{start_utc + i * duration_s}</p:start></p:timePeriod>"
            f"<p:value>{value}</p:value></p:IntervalReading>"
            for i, value in enumerate(values)
            if value is not None
        )
        blocks = f"{USAGE_POINT}/MeterReading/{mid}/IntervalBlock"
        self._entry(
            f"{blocks}/{len(self.entries)}",
            blocks,
            [],
            f"<p:IntervalBlock NS>\n<p:interval><p:duration>{duration_s * len(values)}"
            f"</p:duration><p:start>{start_utc}</p:start></p:interval>\n{readings}\n"
            "</p:IntervalBlock>",
        )
        return self

    def text(self) -> str:
        return (
            '<?xml version="1.0" encoding="UTF-8"?>\n'
            f'<feed xmlns="{ATOM}">\n<id>urn:uuid:feed</id>\n<title>Green Button</title>\n'
            + "\n".join(self.entries)
            + "\n</feed>\n"
        )


DELIVERED_WH: list[str | None] = ["1234", "987", "1500", "0", "2001", "760"]
RECEIVED_MWH: list[str | None] = ["0", "250000", "1", "1999999", "0", "42"]


def net_metered_hourly(
    delivered: list[str | None] = DELIVERED_WH, received: list[str | None] = RECEIVED_MWH
) -> str:
    """Delivered energy in Wh (×10^0), received in mWh (×10^-3), the received ReadingType and
    MeterReading first (so taking "the first ReadingType" would misread both), the delivered
    readings in two blocks given out of order."""
    return (
        EspiFeed()
        .usage_point()
        .reading_type(2, flow=19, power=-3)
        .reading_type(1, flow=1, power=0)
        .meter_reading(2, rid=2)
        .meter_reading(1, rid=1)
        .block(1, JULY_1_UTC + 3 * 3600, 3600, delivered[3:])
        .block(2, JULY_1_UTC, 3600, received)
        .block(1, JULY_1_UTC, 3600, delivered[:3])
        .text()
    )


PREAMBLE = (
    "Name,JANE OWNER\n"
    'Address,"123 N MAIN ST, CHICAGO IL 60601"\n'
    "Account Number,1234567890\n"
    "Service,Service 1\n"
    "\n"
)
HEADER = "TYPE,DATE,START TIME,END TIME,USAGE,UNITS,COST,NOTES"
FIRST_ROW_LINE = PREAMBLE.count("\n") + 2


def export(day: str, starts: list[str], minutes: int = 30, header: str = HEADER) -> str:
    """The export's rows for `starts` (local HH:MM) of one day; USAGE 0.01, 0.02, …"""
    rows = []
    for index, start in enumerate(starts):
        hour, minute = map(int, start.split(":"))
        end = f"{hour:02d}:{minute + minutes - 1:02d}"
        value = (index + 1) / 100
        if "EXPORT" in header:
            rows.append(f"Electric usage,{day},{start},{end},{value},{index / 1000},")
        else:
            rows.append(f"Electric usage,{day},{start},{end},{value},kWh,${value / 10:.2f},")
    return PREAMBLE + header + "\n" + "\n".join(rows) + "\n"


def half_hours(hours: list[int]) -> list[str]:
    return [f"{hour:02d}:{minute:02d}" for hour in hours for minute in (0, 30)]
