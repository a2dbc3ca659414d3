"""The pieces every settings section shares: the section base and the field checks.

Each adapter owns its section's model (e.g. `adapters/comed/settings.py`, `wire/
mqtt_settings.py`) and `controller/settings.py` only assembles them; this module sits low in
the layers (docs/ARCHITECTURE.md) so that every owner may import it. Hosts are checked for
syntax, never resolved (a daemon may start before the network); a URL's user:password is
masked wherever it is printed.
"""

from __future__ import annotations

import ipaddress
import re
from urllib.parse import urlsplit

from pydantic import BaseModel, ConfigDict

__all__ = [
    "MAX_CLIENT_ID_CHARS",
    "MAX_TOPIC_PREFIX_BYTES",
    "REDACTED",
    "Section",
    "check_host",
    "check_host_port",
    "check_http_url",
    "check_topic_prefix",
    "redact_url",
]


class Section(BaseModel):
    """A `[section]` of the config: unknown keys are an error, and no number is inf or NaN
    (`max_price_age_s = inf` would silently switch a guardrail off)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


_HOST_LABEL = re.compile(r"^(?!-)[A-Za-z0-9-]{1,63}(?<!-)$")
_NUMERIC_LABEL = re.compile(r"^[0-9]+$")
_URL_USERINFO = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*://)?(.*)@", re.DOTALL)
REDACTED = "********"
MAX_CLIENT_ID_CHARS = 128
"""MQTT 3.1.1 only guarantees 23; brokers accept more, but not tens of thousands."""


def check_host(host: str) -> str:
    """A syntactically valid host name or IP address (never resolved: a daemon may start
    before the network, and ComEd's name does not resolve on every machine)."""
    text = host.strip("[]")
    try:
        ipaddress.ip_address(text)
        return host
    except ValueError:
        pass
    labels = text.rstrip(".").split(".")
    if not text or len(text) > 253 or not all(_HOST_LABEL.match(label) for label in labels):
        raise ValueError(f"{host!r} is not a valid host name or IP address")
    if _NUMERIC_LABEL.match(labels[-1]):  # no top-level domain is all digits (RFC 3696 2)
        raise ValueError(f"{host!r} is not a valid IP address (and not a host name)")
    return host


def check_host_port(text: str) -> str:
    """`host`, `host:port` or `[v6]:port`: a valid host (`check_host`) and port 1..65535."""
    parts = urlsplit(f"//{text}")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"{text!r} has an invalid port (1..65535)") from None
    if not parts.hostname or parts.username is not None or port == 0:
        raise ValueError(f"{text!r} is not host or host:port")
    check_host(parts.hostname)
    return text


def redact_url(url: str) -> str:
    """The URL with any `user:password@` shown as ********@ (check-config, errors, logs).

    Masks up to the last @, even one in the path: a password may hold an unescaped @ or #,
    and showing too little of a URL is harmless, showing a password is not."""
    return _URL_USERINFO.sub(lambda m: f"{m.group(1) or ''}{REDACTED}@", url, count=1)


def check_http_url(url: str) -> str:
    """An http(s) URL with a syntactically valid host and, if given, a valid port."""
    shown = redact_url(url)
    try:
        parts = urlsplit(url)
    except ValueError:
        raise ValueError(f"{shown!r} is not a valid URL") from None
    if parts.scheme not in ("http", "https"):
        raise ValueError(f"{shown!r} is not an http:// or https:// URL")
    try:
        port = parts.port
    except ValueError:
        raise ValueError(f"{shown!r} has an invalid port") from None
    if not parts.hostname:
        raise ValueError(f"{shown!r} has no host")
    check_host(parts.hostname)
    if port is not None and not 1 <= port <= 65535:
        raise ValueError(f"{shown!r} has an invalid port")
    return url


MAX_TOPIC_PREFIX_BYTES = 1024
_TOPIC_FORBIDDEN = re.compile(r"[+#\x00-\x1f\x7f-\x9f]")


def check_topic_prefix(prefix: str) -> str:
    """A topic prefix the controller can append `/battery/state` etc. to, and subscribe to.

    Empty means the default. Otherwise: levels joined by "/", none empty (so no leading or
    trailing "/", no "//": an empty level is a different topic from what an owner's ACL or
    dashboard names), no wildcard + or #, no control characters, not starting with $ (the
    broker's own), at most 1024 bytes (MQTT allows 65535 for the whole topic)."""
    if not prefix:
        return prefix
    if _TOPIC_FORBIDDEN.search(prefix) or prefix.startswith("$"):
        raise ValueError(
            f"{prefix!r}: a topic prefix may not contain the wildcards + or #, a control "
            "character, or start with $ (reserved by the broker)"
        )
    if "" in prefix.split("/"):
        raise ValueError(
            f"{prefix!r}: a topic prefix is levels joined by / with none empty (no leading or "
            'trailing /, no //), e.g. "rtp-battery/home" (empty = rtp-battery/<site_id>)'
        )
    if len(prefix.encode()) > MAX_TOPIC_PREFIX_BYTES:
        raise ValueError(f"topic prefix longer than {MAX_TOPIC_PREFIX_BYTES} bytes")
    return prefix
