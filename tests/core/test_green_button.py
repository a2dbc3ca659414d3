"""Green Button downloads read into the home's load series: the ESPI Atom XML (readings linked
to their ReadingType the ESPI way, Wh × 10^powerOfTenMultiplier, delivered → load, received →
PV) and the utilities' CSV export (Chicago wall clock, both DST days), each mistake with its
line. The files are built in the published layouts (tests/green_button_files.py)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from controller.core.errors import HomeEnergyFileError
from controller.core.green_button import (
    is_green_button,
    parse_espi_xml,
    parse_green_button,
    parse_green_button_csv,
)
from controller.core.home_energy import HomeEnergy
from controller.core.timestamps import parse_iso_utc
from tests.green_button_files import (
    ATOM,
    DELIVERED_WH,
    FIRST_ROW_LINE,
    JULY_1_UTC,
    PREAMBLE,
    RECEIVED_MWH,
    EspiFeed,
    export,
    half_hours,
    net_metered_hourly,
)


def test_espi_hourly_load_and_pv_in_kwh_exactly() -> None:
    energy = parse_espi_xml(net_metered_hourly(), "/downloads/comed_usage.xml")
    assert (energy.start_utc, energy.interval_s, len(energy)) == (JULY_1_UTC, 3600, 6)
    assert energy.load_kwh.tolist() == [1.234, 0.987, 1.5, 0.0, 2.001, 0.76]
    assert energy.pv_kwh.tolist() == [0.0, 0.25, 0.000001, 1.999999, 0.0, 0.000042]
    assert (energy.name, energy.source) == ("comed_usage", "/downloads/comed_usage.xml")


def test_espi_fifteen_minutes_with_one_reading_type_and_prefixed_elements() -> None:
    values = [str(100 + 7 * i) for i in range(96)]
    text = (
        EspiFeed(prefix="espi:")
        .usage_point()
        .reading_type(1, flow=1, power=-3)  # the only ReadingType: used for every block
        .block(9, JULY_1_UTC, 900, values[:40])  # no MeterReading 9: the only type applies
        .block(9, JULY_1_UTC + 40 * 900, 900, values[40:])
        .text()
    )
    energy = parse_green_button("\ufeff\n  " + text, "quarter.xml")
    assert (energy.start_utc, energy.interval_s, len(energy)) == (JULY_1_UTC, 900, 96)
    assert energy.load_kwh.tolist() == [(100 + 7 * i) / 1e6 for i in range(96)]
    assert not energy.has_pv


def test_repeated_readings_that_agree_are_merged() -> None:
    feed = EspiFeed().usage_point().reading_type(1, flow=1, power=0)
    text = (
        feed.block(1, JULY_1_UTC, 3600, ["1", "2", "3"])
        .block(1, JULY_1_UTC + 3600, 3600, ["2", "3", "4"])
        .text()
    )
    assert parse_espi_xml(text, "overlap.xml").load_kwh.tolist() == [0.001, 0.002, 0.003, 0.004]


def line_of(text: str, needle: str) -> int:
    return text[: text.index(needle)].count("\n") + 1


def refused(
    text: str,
    says: str,
    line: int | None = None,
    parse: Callable[[str, str], HomeEnergy] = parse_espi_xml,
) -> None:
    with pytest.raises(HomeEnergyFileError, match=says) as caught:
        parse(text, "usage.xml")
    assert caught.value.line == line, caught.value
    assert str(caught.value).startswith("usage.xml:" if line is None else f"usage.xml:{line}: ")


def test_a_missing_interval_is_refused_naming_it() -> None:
    gap = 4  # 2024-07-01T09:00:00Z, 04:00 CDT: in neither direction
    delivered = [None if index == gap else value for index, value in enumerate(DELIVERED_WH)]
    received = [None if index == gap else value for index, value in enumerate(RECEIVED_MWH)]
    text = net_metered_hourly(delivered, received)
    after = f"<start>{JULY_1_UTC + 5 * 3600}</start></timePeriod><value>760<"
    refused(
        text,
        r"1 interval\(s\) missing: 2024-07-01T09:00:00Z \(2024-07-01 04:00 CDT Chicago\); "
        "the series must be complete: download those days again",
        line_of(text, after),
    )
    delivered = [None if index in (1, 2, 4) else value for index, value in enumerate(delivered)]
    feed = EspiFeed().usage_point().reading_type(1, flow=1, power=0)
    text = feed.block(1, JULY_1_UTC, 3600, delivered).text()
    refused(
        text,
        r"2 interval\(s\) missing: 2024-07-01T06:00:00Z .* … 2024-07-01T07:00:00Z",
        line_of(text, "<value>0<"),
    )


def test_received_energy_must_cover_every_interval() -> None:
    received = [*RECEIVED_MWH[:5], None]
    text = net_metered_hourly(received=received)
    says = "no received energy for the interval starting 2024-07-01T10:00:00Z"
    refused(text, says, line_of(text, "<value>760<"))
    delivered = [*DELIVERED_WH[:5], None]
    text = net_metered_hourly(delivered=delivered)
    says = "no delivered energy for the interval starting 2024-07-01T10:00:00Z"
    refused(text, says, line_of(text, "<value>42<"))


def test_disagreeing_repeats_and_mixed_lengths_are_refused() -> None:
    feed = EspiFeed().usage_point().reading_type(1, flow=1, power=0)
    twice = feed.block(1, JULY_1_UTC, 3600, ["1", "2"]).block(1, JULY_1_UTC + 3600, 3600, ["5"])
    text = twice.text()
    refused(text, "0.002 and 0.005 kWh for 2024-07-01T06:00:00Z", line_of(text, "<value>5<"))
    feed = EspiFeed().usage_point().reading_type(1, flow=1, power=0)
    text = feed.block(1, JULY_1_UTC, 3600, ["1"]).block(1, JULY_1_UTC + 3600, 900, ["1"]).text()
    refused(
        text,
        "readings of 3600 s and of 900 s",
        line_of(text, "<IntervalReading><timePeriod><duration>900"),
    )


def test_broken_xml_is_refused_with_the_parsers_line() -> None:
    text = net_metered_hourly()
    line = line_of(text, "<value>987</value>")
    broken = text.replace("<value>987</value>", "<value>987</valu>")
    refused(broken, "not well-formed XML", line)
    refused("\ufeff\n\n  " + broken, "not well-formed XML", line + 2, parse_green_button)
    refused(text[: len(text) // 2], "not well-formed XML", text[: len(text) // 2].count("\n") + 1)


def test_a_doctype_is_refused_before_parsing() -> None:
    laughs = (
        '<?xml version="1.0"?>\n<!DOCTYPE feed [\n<!ENTITY a "aaaaaaaaaa">\n'
        '<!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">\n]>\n'
        f'<feed xmlns="{ATOM}"><title>&b;</title></feed>\n'
    )
    refused(laughs, "DOCTYPE, refused", 2)


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ("<uom>72</uom>", "ReadingType uom '169' is not 72"),
        ("<flowDirection>1</flowDirection>", "flowDirection '4' is neither 1"),
        ("<accumulationBehaviour>4</accumulationBehaviour>", "bulkQuantity register reads"),
        ("<powerOfTenMultiplier>0</powerOfTenMultiplier>", "powerOfTenMultiplier 'k' is not an"),
    ],
)
def test_reading_types_we_cannot_read_are_refused_at_their_line(change: str, says: str) -> None:
    text = EspiFeed().usage_point().reading_type(1, 1, 0).block(1, JULY_1_UTC, 3600, ["1"]).text()
    replacement = {"uom": "169", "flowDirection": "4", "accumulationBehaviour": "1"}
    name = change[1 : change.index(">")]
    bad = text.replace(change, f"<{name}>{replacement.get(name, 'k')}</{name}>")
    assert bad != text
    refused(bad, says, line_of(bad, "<ReadingType "))


def test_links_that_lead_nowhere_are_refused() -> None:
    feed = EspiFeed().usage_point().reading_type(1, 1, 0).reading_type(2, 19, 0)
    text = feed.meter_reading(1, rid=1).block(7, JULY_1_UTC, 3600, ["1"]).text()
    refused(
        text,
        "IntervalBlock links up to .*MeterReading/7, no MeterReading's self",
        line_of(text, "<entry>\n<id>urn:uuid:4<"),
    )
    feed = EspiFeed().usage_point().reading_type(1, 1, 0).reading_type(2, 19, 0)
    text = feed.meter_reading(1, rid=3).block(1, JULY_1_UTC, 3600, ["1"]).text()
    refused(
        text,
        "MeterReading entry links to no ReadingType",
        line_of(text, "<entry>\n<id>urn:uuid:3<"),
    )


@pytest.mark.parametrize(
    ("old", "new", "says"),
    [
        ("<value>987</value>", "<value>-987</value>", "value '-987' is not a number ≥ 0"),
        ("<value>987</value>", "<value>9e99</value>", "is over 200 kW: a unit error"),
        ("<value>987</value>", "<value>NaN</value>", "value 'NaN' is not a number"),
        ("<value>987</value>", "<value>1e99999999</value>", "is not a number ≥ 0"),
    ],
)
def test_bad_values_name_their_reading(old: str, new: str, says: str) -> None:
    text = net_metered_hourly()
    refused(text.replace(old, new), says, line_of(text, old))


def test_not_a_usage_feed_is_refused() -> None:
    refused("<html><body>Sign in</body></html>", "not an Atom feed")
    refused(EspiFeed().usage_point().reading_type(1, 1, 0).text(), "no IntervalBlock")
    refused(EspiFeed().usage_point().text(), "no ReadingType")


# --- the CSV export -------------------------------------------------------------------------


def test_the_fall_back_day_has_25_contiguous_hours() -> None:
    hours = [0, 1, 1, *range(2, 24)]  # 01:xx twice: first CDT, then CST
    energy = parse_green_button_csv(export("2024-11-03", half_hours(hours)), "fall.csv")
    assert len(energy) == 50
    assert energy.start_utc == parse_iso_utc("2024-11-03T05:00:00Z")
    assert energy.end_utc == parse_iso_utc("2024-11-04T06:00:00Z")
    assert energy.interval_s == 1800
    assert energy.load_kwh.tolist() == [(i + 1) / 100 for i in range(50)]


def test_the_spring_forward_day_has_23_hours_and_no_0200() -> None:
    hours = [0, 1, *range(3, 24)]
    energy = parse_green_button_csv(export("2024-03-10", half_hours(hours)), "spring.csv")
    assert (len(energy), energy.start_utc) == (46, parse_iso_utc("2024-03-10T06:00:00Z"))
    assert energy.end_utc == parse_iso_utc("2024-03-11T05:00:00Z")
    text = export("2024-03-10", half_hours([0, 1, 2, *range(3, 24)]))
    refused(
        text,
        "2024-03-10 02:00 does not exist in Chicago",
        FIRST_ROW_LINE + 4,
        parse_green_button_csv,
    )


def test_fifteen_minute_rows_and_a_missing_one() -> None:
    starts = [f"{h:02d}:{m:02d}" for h in range(24) for m in (0, 15, 30, 45)]
    energy = parse_green_button(export("2024-07-01", starts, minutes=15), "quarter.csv")
    assert (energy.start_utc, energy.interval_s, len(energy)) == (JULY_1_UTC, 900, 96)
    assert energy.load_kwh[:3].tolist() == [0.01, 0.02, 0.03]
    text = export("2024-07-01", starts[:10] + starts[11:], minutes=15)
    refused(
        text,
        r"1 interval\(s\) missing: 2024-07-01T07:30:00Z \(2024-07-01 02:30 CDT",
        FIRST_ROW_LINE + 10,
        parse_green_button_csv,
    )


def test_import_and_export_columns_give_load_and_pv() -> None:
    header = "TYPE,DATE,START TIME,END TIME,IMPORT (kWh),EXPORT (kWh),NOTES"
    energy = parse_green_button(
        export("2024-07-01", half_hours(list(range(24))), 30, header), "net.csv"
    )
    assert energy.load_kwh.tolist() == [(i + 1) / 100 for i in range(48)]
    assert energy.pv_kwh.tolist() == [i / 1000 for i in range(48)]
    assert energy.has_pv


@pytest.mark.parametrize(
    ("old", "new", "row", "says"),
    [
        (",0.03,kWh,", ",0.03,therms,", 2, "UNITS 'therms' is not kWh"),
        (",0.03,kWh,", ",abc,kWh,", 2, "USAGE 'abc' is not a number ≥ 0"),
        (",0.03,kWh,", ",-0.03,kWh,", 2, "USAGE '-0.03' is not a number ≥ 0"),
        ("2024-07-01,01:00,", "07/01/2024,01:00,", 2, "is not YYYY-MM-DD HH:MM"),
        ("2024-07-01,01:00,", "2024-07-01,00:00,", 2, "not after the row before"),
        ("2024-07-01,01:30,", "2024-07-01,01:10,", 3, "600 s after .*, not 1800 s: intervals"),
        (",0.03,kWh,$0.00,\n", ",0.03\n", 2, "5 fields, need 6"),
        ("2024-07-01,01:00,", "9999-12-31,23:00,", 2, "outside the years a meter reads"),
    ],
)
def test_csv_mistakes_name_their_line(old: str, new: str, row: int, says: str) -> None:
    text = export("2024-07-01", half_hours([0, 1, 2]))
    assert old in text
    refused(text.replace(old, new, 1), says, FIRST_ROW_LINE + row, parse_green_button_csv)


def test_not_an_export_is_refused() -> None:
    refused(
        "Name,JANE\nhello\n",
        "no header row like TYPE,DATE,START TIME",
        None,
        parse_green_button_csv,
    )
    refused(
        PREAMBLE + "TYPE,DATE,START TIME,END TIME,COST\n",
        "no USAGE",
        FIRST_ROW_LINE - 1,
        parse_green_button_csv,
    )
    one_row = export("2024-07-01", ["00:00"])
    refused(one_row, "at least two intervals", None, parse_green_button_csv)


def test_sniffing() -> None:
    assert is_green_button(net_metered_hourly())
    assert is_green_button("\ufeff" + export("2024-07-01", ["00:00", "00:30"]))
    assert not is_green_button("interval_end_utc,load_kwh\n2024-07-01T05:30:00Z,1\n")
    energy = parse_green_button("\ufeff" + export("2024-07-01", half_hours([0, 1])), "x.csv")
    assert np.array_equal(energy.load_kwh, [0.01, 0.02, 0.03, 0.04])
