"""`[comed]`: the ComEd adapter's own settings (the client and the archive read them; the
registry builds both from them). `publication_delay_s` moved to `[prices]` (the print timing
is no ComEd matter); the old key is still read, with a warning (controller/settings.py)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator

from controller.setting_fields import Section, check_http_url

__all__ = ["COMED_API_URL", "DAY_AHEAD_FEED_URL", "ComedSettings", "day_ahead_url_beside"]

COMED_API_URL = "https://hourlypricing.comed.com/api"
DAY_AHEAD_FEED_URL = "https://hourlypricing.comed.com/rrtp/ServletFeed"
"""ComEd's 5-minute API and day-ahead feed: the defaults of `[comed]`."""


def day_ahead_url_beside(base_url: str) -> str:
    """The day-ahead feed next to a 5-minute API base URL (ComEd's, or the replay's)."""
    return base_url.rstrip("/").removesuffix("/api") + "/rrtp/ServletFeed"


class ComedSettings(Section):
    """ComEd Hourly Pricing API (or the simulator's compatible API)."""

    base_url: str = Field(COMED_API_URL, description="API base URL")
    publication_delay_s: int = Field(
        300,
        ge=0,
        le=3600,
        description="moved to [prices] publication_delay_s (still read here, with a warning; "
        "always equal to it)",
    )
    day_ahead_url: str | None = Field(
        None,
        description="day-ahead feed, for profiles that observe it; default: base_url with "
        f"/api replaced by /rrtp/ServletFeed ({DAY_AHEAD_FEED_URL})",
    )

    def resolved_day_ahead_url(self) -> str:
        """The day-ahead feed URL: set, or beside the 5-minute API (ComEd or the replay)."""
        return self.day_ahead_url or day_ahead_url_beside(self.base_url)

    @field_validator("base_url", "day_ahead_url")
    @classmethod
    def _http_url(cls, url: str | None) -> str | None:
        return None if url is None else check_http_url(url)

    connect_timeout_s: float = Field(5.0, gt=0, le=120, description="TCP connect timeout")
    read_timeout_s: float = Field(20.0, gt=0, le=300, description="read timeout per request")
    max_attempts: int = Field(3, ge=1, le=10, description="attempts per request (5xx, timeouts)")
    backoff_s: float = Field(2.0, ge=0, le=60, description="first retry delay; doubles each time")
    tick_deadline_s: float = Field(
        45,
        gt=0,
        le=600,
        description="all fetches of one tick share this budget: each request's timeout is cut "
        "to what is left, so a hanging API cannot hold a tick (or a shutdown) for minutes",
    )
    interval_stamp: Literal["end", "start"] = Field(
        "end", description="whether a print's millisUTC marks its interval's end or start"
    )
    min_prints_per_hour: int = Field(
        10, ge=1, le=12, description="prints (of 12) an hour needs to count as complete"
    )
