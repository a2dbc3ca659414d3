"""The home's load file on disk: ours or a Green Button download (XML or CSV) read from a real
file, written back atomically in our format and read again unchanged, fingerprinted; a file too
big, not UTF-8, missing or of no known format is refused with what to do."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from controller import home_files
from controller.core.home_energy import HomeEnergy
from controller.errors import HomeEnergyFileError
from controller.home_files import (
    MAX_HOME_FILE_BYTES,
    home_file_sha256,
    load_home_file,
    save_home_file,
)
from tests.green_button_files import JULY_1_UTC, export, half_hours, net_metered_hourly


def same(one: HomeEnergy, other: HomeEnergy) -> bool:
    return (
        (one.start_utc, one.interval_s) == (other.start_utc, other.interval_s)
        and np.array_equal(one.load_kwh, other.load_kwh)
        and np.array_equal(one.pv_kwh, other.pv_kwh)
    )


def test_espi_xml_round_trips_through_our_format(tmp_path: Path) -> None:
    download = tmp_path / "comed_usage.xml"
    download.write_text(net_metered_hourly(), encoding="utf-8")
    energy = load_home_file(download)
    assert (energy.start_utc, len(energy), energy.has_pv) == (JULY_1_UTC, 6, True)
    ours = tmp_path / "home" / "load.csv"
    save_home_file(energy, ours)
    assert ours.read_text().startswith("interval_end_utc,load_kwh,pv_kwh\n2024-07-01T06:00:00Z,")
    again = load_home_file(ours)
    assert same(again, energy)
    assert again.pv_kwh.tolist() == [0.0, 0.25, 0.000001, 1.999999, 0.0, 0.000042]
    assert sorted(path.name for path in ours.parent.iterdir()) == ["load.csv"]  # no temp file


def test_a_green_button_csv_is_recognised_and_round_trips(tmp_path: Path) -> None:
    download = tmp_path / "Electric_60_Minute_2024-11-03.csv"
    download.write_text("\ufeff" + export("2024-11-03", half_hours([0, 1, 1, *range(2, 24)])))
    energy = load_home_file(str(download))
    assert (len(energy), energy.interval_s, energy.has_pv) == (50, 1800, False)
    ours = tmp_path / "load.csv"
    save_home_file(energy, ours)
    assert ours.read_text().startswith("interval_end_utc,load_kwh\n")
    assert same(load_home_file(ours), energy)


def test_saving_again_replaces_the_file_and_its_fingerprint(tmp_path: Path) -> None:
    download = tmp_path / "usage.xml"
    download.write_text(net_metered_hourly())
    energy = load_home_file(download)
    ours = tmp_path / "load.csv"
    save_home_file(energy, ours)
    first = home_file_sha256(ours)
    assert first == hashlib.sha256(ours.read_bytes()).hexdigest()
    save_home_file(energy.between(JULY_1_UTC, JULY_1_UTC + 3 * 3600), ours)
    assert home_file_sha256(ours) != first
    assert len(load_home_file(ours)) == 3


def test_a_file_over_200_mib_is_refused_unread(tmp_path: Path) -> None:
    big = tmp_path / "huge.xml"
    with big.open("wb") as handle:
        handle.write(b"<feed>")
        handle.truncate(MAX_HOME_FILE_BYTES + 1)  # sparse: nothing is written
    with pytest.raises(HomeEnergyFileError, match="is over the 200 MiB a load file may have"):
        load_home_file(big)


def test_the_size_limit_is_inclusive(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "load.csv"
    path.write_text("interval_end_utc,load_kwh\n2024-07-01T05:30:00Z,0.5\n2024-07-01T06:00:00Z,1\n")
    monkeypatch.setattr(home_files, "MAX_HOME_FILE_BYTES", path.stat().st_size)
    assert len(load_home_file(path)) == 2
    monkeypatch.setattr(home_files, "MAX_HOME_FILE_BYTES", path.stat().st_size - 1)
    with pytest.raises(HomeEnergyFileError, match="a load file may have"):
        load_home_file(path)


def test_bytes_that_are_not_utf8_name_their_line(tmp_path: Path) -> None:
    path = tmp_path / "load.csv"
    path.write_bytes(
        b"interval_end_utc,load_kwh\n2024-07-01T06:00:00Z,1\n2024-07-01T07:00:00Z,\xe9\n"
    )
    with pytest.raises(HomeEnergyFileError, match="not UTF-8 text") as caught:
        load_home_file(path)
    assert caught.value.line == 3
    assert str(caught.value).startswith(f"{path}:3: ")


def test_missing_directory_and_unknown_files_are_refused(tmp_path: Path) -> None:
    with pytest.raises(HomeEnergyFileError, match="file not found"):
        load_home_file(tmp_path / "absent.csv")
    with pytest.raises(HomeEnergyFileError, match="is a directory"):
        load_home_file(tmp_path)
    other = tmp_path / "prices.csv"
    other.write_text("hour_start_utc,price_cents_per_kwh\n2024-07-01T05:00:00Z,3.1\n")
    with pytest.raises(HomeEnergyFileError, match="or give a Green Button download") as caught:
        load_home_file(other)
    assert caught.value.line == 1


def test_our_own_csv_is_still_read_as_ours(tmp_path: Path) -> None:
    path = tmp_path / "load.csv"
    path.write_text(
        "interval_end_utc,load_kwh\n2024-07-01T05:30:00Z,0.5\n2024-07-01T06:00:00Z,0.7\n"
    )
    energy = load_home_file(path)
    assert (energy.start_utc, energy.interval_s, energy.load_kwh.tolist()) == (
        JULY_1_UTC,
        1800,
        [0.5, 0.7],
    )
