"""The print timing moved from `[comed]` to `[prices]` (issue 21): old config files and
variables still load, with one warning saying where it went; the two keys never disagree."""

import logging
from pathlib import Path

import pytest

from controller.settings import ConfigError, load_settings

MOVED = "moved to [prices] publication_delay_s"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "controller.toml"
    path.write_text(text)
    return path


def _moved_warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if MOVED in r.getMessage()]


def test_the_new_key_sets_the_timing_without_a_warning(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING):
        settings = load_settings(_write(tmp_path, "[prices]\npublication_delay_s = 120\n"))
    assert settings.prices.publication_delay_s == 120
    assert settings.slot_timing().publication_delay_s == 120
    assert settings.comed.publication_delay_s == 120  # mirrored for readers not yet moved
    assert not _moved_warnings(caplog)


def test_the_defaults_agree_and_say_nothing(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        settings = load_settings(None)
    assert settings.prices.publication_delay_s == settings.comed.publication_delay_s == 300
    assert not _moved_warnings(caplog)


def test_an_old_file_still_loads_with_one_warning_naming_the_new_place(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING):
        settings = load_settings(_write(tmp_path, "[comed]\npublication_delay_s = 90\n"))
    assert settings.prices.publication_delay_s == 90
    assert settings.slot_timing().publication_delay_s == 90
    (warning,) = _moved_warnings(caplog)
    assert "comed.publication_delay_s" in warning and "RTP_BATTERY_PRICES__" in warning


def test_the_old_variable_still_counts_with_the_warning(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setenv("RTP_BATTERY_COMED__PUBLICATION_DELAY_S", "60")
    with caplog.at_level(logging.WARNING):
        settings = load_settings(None)
    assert settings.prices.publication_delay_s == 60
    assert len(_moved_warnings(caplog)) == 1


def test_the_new_variable_works(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("RTP_BATTERY_PRICES__PUBLICATION_DELAY_S", "30")
    assert load_settings(None).slot_timing().publication_delay_s == 30


def test_old_and_new_keys_that_disagree_are_refused(tmp_path: Path) -> None:
    text = "[comed]\npublication_delay_s = 90\n[prices]\npublication_delay_s = 120\n"
    with pytest.raises(ConfigError, match=r"disagree: the key moved to \[prices\]"):
        load_settings(_write(tmp_path, text))


def test_old_and_new_keys_that_agree_load(tmp_path: Path) -> None:
    text = "[comed]\npublication_delay_s = 90\n[prices]\npublication_delay_s = 90\n"
    assert load_settings(_write(tmp_path, text)).prices.publication_delay_s == 90


@pytest.mark.parametrize("section", ["comed", "prices"])
def test_both_keys_are_bounded(tmp_path: Path, section: str) -> None:
    path = _write(tmp_path, f"[{section}]\npublication_delay_s = 3601\n")
    with pytest.raises(ConfigError, match=rf"{section}\.publication_delay_s"):
        load_settings(path)
