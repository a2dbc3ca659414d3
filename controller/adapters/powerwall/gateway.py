"""The Tesla gateway through pypowerwall, opened so that it contacts only what the owner set.

pypowerwall's defaults try more than the host it is given: with `failover` on it falls back
from the local gateway to Tesla's FleetAPI and cloud, and with no host at all it goes to the
cloud. The bridge opens it with `failover=False`, `cloudmode=False`, the configured host
only (there is no default host: never the gateway's usual LAN address), its login cache under
the state dir, and a short read cache, so a poll reads the charge afresh.
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path
from typing import Any

from controller.adapters.powerwall.bridge import BridgeError, Gateway
from controller.adapters.powerwall.settings import PowerwallSettings

__all__ = ["open_gateway"]

log = logging.getLogger(__name__)


def open_gateway(p: PowerwallSettings, state_dir: Path) -> Gateway:
    """Connect to `powerwall.host` (the login cache under `state_dir` unless set); BridgeError
    saying what to set when it cannot."""
    if not p.host:
        raise BridgeError(
            "powerwall.host is not set: give the gateway's address on your LAN (the bridge "
            "never guesses one, nor uses Tesla's cloud)"
        )
    if p.strategy == "dispatch" and (p.rsa_key_path is None or p.gw_pwd is None):
        raise BridgeError(
            'strategy = "dispatch" needs powerwall.rsa_key_path (the paired key) and gw_pwd'
        )
    if p.strategy == "mode" and p.password is None:
        raise BridgeError('strategy = "mode" needs powerwall.password (the customer password)')
    cache = p.cache_file or state_dir / "powerwall" / "auth.json"
    cache.parent.mkdir(parents=True, exist_ok=True)
    import pypowerwall  # heavy (protobuf, httpx): only the bridge needs it

    with warnings.catch_warnings():
        # the gateway's certificate is self-signed; pypowerwall does not verify it
        warnings.filterwarnings("ignore", message="Unverified HTTPS request")
        gateway: Any = pypowerwall.Powerwall(
            host=p.host,
            password=p.password.get_secret_value() if p.password else "",
            timezone="America/Chicago",
            pwcacheexpire=1,
            timeout=int(max(1, p.timeout_s)),
            cachefile=str(cache),
            authpath=str(Path(cache).parent),
            cloudmode=False,
            fleetapi=False,
            failover=False,
            gw_pwd=p.gw_pwd.get_secret_value() if p.gw_pwd else None,
            rsa_key_path=str(p.rsa_key_path) if p.rsa_key_path else None,
        )
    if not gateway.is_connected():
        raise BridgeError(
            f"cannot log in to the Powerwall gateway at {p.host} (check powerwall.host, "
            "powerwall.password and that this machine reaches the gateway)"
        )
    log.info("connected to the Powerwall gateway at %s (%s)", p.host, gateway.mode)
    return gateway  # type: ignore[no-any-return]
