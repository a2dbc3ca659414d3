"""The home's 5-minute meter reads, from the gateway's polled power (docs/HOME.md).

A Powerwall gateway reports instantaneous power (`pypowerwall` `load()` and `solar()`, W), not
interval energy. The bridge polls it every `powerwall.poll_s` and integrates each sample over
the time since the one before (the power held since then), split at the 5-minute marks; a read
is kept when its samples cover at least 80 % of its interval (scaled to the whole interval),
else the interval is a gap — never filled. A sample that is no power (not a number, a load
below 0 or above 200 kW), or one after a pause of more than three polls, restarts the
integration from the next good sample: the span in between is not covered, and the interval
keeps what was sampled before it (one lost poll costs its seconds, not the interval, which the
daemon would miss for an hour: `stale_home_load` needs twelve reads in a row). The last two
hours of reads go out on every state (`home_intervals`), so a daemon behind the meter decides
on them exactly as on the simulated Powerwall's.
"""

from __future__ import annotations

import math
from collections import deque
from datetime import UTC, datetime

from controller.wire.messages import HOME_INTERVAL_S, MAX_HOME_INTERVALS

__all__ = ["MIN_COVERAGE", "MeterReads"]

MIN_COVERAGE = 0.8
"""The share of an interval a read's samples must cover."""
LIMIT_W = 200_000.0
JOULES_PER_KWH = 3.6e6


def _power(reading: object, solar: bool) -> float | None:
    """Watts, or None for no power (a small negative solar reading is an inverter's own draw:
    0)."""
    if isinstance(reading, bool) or not isinstance(reading, int | float):
        return None
    watts = float(reading)
    if not math.isfinite(watts) or watts > LIMIT_W or (watts < 0 and not solar):
        return None
    return max(watts, 0.0)


class MeterReads:
    """Integrates polled power into the last `MAX_HOME_INTERVALS` 5-minute reads."""

    def __init__(self, poll_s: float) -> None:
        self.max_gap_s = 3 * poll_s
        self._last_utc: float | None = None
        self._bucket_end = 0
        self._joules = [0.0, 0.0]  # load, solar
        self._covered_s = 0.0
        self.reads: deque[tuple[int, float, float]] = deque(maxlen=MAX_HOME_INTERVALS)

    def add(self, now_utc: float, load_reading: object, solar_reading: object) -> None:
        """One polled sample (the gateway's `load()` and `solar()`)."""
        load_w, solar_w = _power(load_reading, False), _power(solar_reading, True)
        last = self._last_utc
        if load_w is None or solar_w is None:
            self._last_utc = None
            return
        if last is not None and now_utc == last:
            return  # the same instant again: nothing to integrate
        self._last_utc = now_utc
        if last is not None and now_utc < last:  # the clock stepped back: those reads recur
            while self.reads and self.reads[-1][0] > now_utc:
                self.reads.pop()
            self._open(now_utc)
            return
        if last is None or now_utc - last > self.max_gap_s:
            # a first sample, or one after a lost sample or a pause: integrate from here on
            if now_utc >= self._bucket_end:
                self._close()  # the break ended the interval: kept if it was covered enough
                self._open(now_utc)
            return
        start = last
        while start < now_utc:
            if start >= self._bucket_end:
                self._close()
                self._open(start)
            end = min(now_utc, self._bucket_end)
            seconds = end - start
            self._joules[0] += load_w * seconds
            self._joules[1] += solar_w * seconds
            self._covered_s += seconds
            start = end
        if now_utc >= self._bucket_end:
            self._close()
            self._open(now_utc)

    def _open(self, moment_utc: float) -> None:
        self._bucket_end = (int(moment_utc) // HOME_INTERVAL_S + 1) * HOME_INTERVAL_S
        self._joules = [0.0, 0.0]
        self._covered_s = 0.0

    def _close(self) -> None:
        if self._covered_s >= MIN_COVERAGE * HOME_INTERVAL_S:
            scale = HOME_INTERVAL_S / self._covered_s / JOULES_PER_KWH
            load_kwh, pv_kwh = (j * scale for j in self._joules)
            self.reads.append((self._bucket_end, load_kwh, pv_kwh))
        self._covered_s = 0.0

    def intervals(self, now_utc: float) -> list[dict[str, object]]:
        """The reads for a state stamped `now_utc`'s `home_intervals`, oldest first: those of
        the last two hours (a state carries no older one: after gaps the deque holds some)."""
        oldest = now_utc - MAX_HOME_INTERVALS * HOME_INTERVAL_S
        return [
            {
                "interval_end_utc": datetime.fromtimestamp(end, UTC),
                "load_kwh": round(load, 6),
                "pv_kwh": round(pv, 6),
            }
            for end, load, pv in self.reads
            if oldest <= end <= now_utc
        ]
