"""Hostile `home_intervals` for the battery state: the meter reads a battery behind the meter
reports (wire/messages.py `HomeInterval`), each wrong in one way.

The `hostile_payload` row (live_attacks.py) publishes them on the state topic of a running
daemon, and tests/integration/test_home_bridge_e2e.py sends them, freshly stamped, to a daemon
serving `da5-home` behind the Powerwall bridge: the parser must refuse every one (a
`PayloadError`, never another exception on paho's thread), so nothing of them is stored and
control goes on. A module of its own because live_attacks.py is at the size limit.
"""

from __future__ import annotations

from controller.core.timestamps import format_iso_utc

__all__ = ["FAR_END", "hostile_home_intervals"]

FAR_END = "9999-12-31T23:59:59-14:00"
"""Year 10000 in UTC: what `astimezone` cannot represent."""
STEP_S = 300


def _read(at: int | str, load: object = 0.1, pv: object = 0.0) -> dict[str, object]:
    """One read as the wire spells it (`at`: epoch seconds, or the timestamp's text)."""
    stamp = at if isinstance(at, str) else format_iso_utc(at)
    return {"interval_end_utc": stamp, "load_kwh": load, "pv_kwh": pv}


def hostile_home_intervals(as_of_utc: int) -> list[object]:
    """`home_intervals` values each of which refuses a state stamped `as_of_utc`: the reads
    lie on the 5-minute grid and end by it unless that is the fault."""
    end = as_of_utc - as_of_utc % STEP_S
    odd: list[object] = [1e308, -1e308, float("nan"), "NaN", -0.1, 10**400, None, []]
    far = (FAR_END, "0001-01-01T00:05:00+14:00", "2026-01-01T00:05:00")  # the last: naive
    runs = [[_read(end - STEP_S * k) for k in range(n - 1, -1, -1)] for n in (25, 10_000)]
    return [
        *([_read(end, value)] for value in odd),
        *([_read(end, 0.1, value)] for value in odd),
        *runs,  # one more than the 24 a state may carry; 10 000 (too large a payload too)
        *([_read(stamp)] for stamp in far),
        [_read(end + STEP_S)],  # ends after the state's own time
        [_read(end - STEP_S // 2)],  # off the grid
        [_read(format_iso_utc(end)[:-1] + ".5Z")],  # off the grid by half a second
        [_read(end - STEP_S), _read(end - STEP_S)],  # the same read twice
        [_read(end), _read(end - STEP_S)],  # descending
        [_read(end) | {"meter": "main"}],
        "0.1 kWh",
        ["0.1"],
        {},
        None,
    ]
