"""A stand-in for a Tesla gateway's local HTTPS API on 127.0.0.1, as pypowerwall's local mode
uses it: `POST /api/login/Basic` (cookies), `GET /api/status`, `GET /api/system_status/soe`,
`GET|POST /api/operation`, `GET /api/meters/aggregates` (the home's load and solar power).
Anything else is a 404, which pypowerwall treats as "not there".

Only the calls the bridge's `mode` strategy makes; every request is recorded, so a test can say
what reached the gateway and that nothing else did. The TLS certificate is self-signed and
made at start (the real gateway's is too; pypowerwall does not verify it). The signed
TEDAPI protobuf of the `dispatch` strategy is not stood in for (tests record the library
calls instead).
"""

from __future__ import annotations

import datetime as dt
import json
import ssl
import tempfile
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, ClassVar

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID

__all__ = ["GatewayStandIn", "GatewayState"]

COOKIE = "AuthCookie=stand-in; Path=/"
RECORD = "UserRecord=stand-in; Path=/"


@dataclass
class GatewayState:
    """What the stand-in gateway holds and what it was asked."""

    soe_percent: float = 50.0
    mode: str = "self_consumption"
    reserve_percent: float = 20.0
    load_w: float = 1200.0
    solar_w: float = 0.0
    """The home's power the gateway reports on `/api/meters/aggregates`."""
    password: str = "customer-pw"
    requests: list[tuple[str, str, Any]] = field(default_factory=list)
    """(method, path, JSON body or None) of every request, in order."""
    lock: threading.Lock = field(default_factory=threading.Lock)

    def operations(self) -> list[dict[str, Any]]:
        """The bodies of every `POST /api/operation`."""
        with self.lock:
            return [b for m, p, b in self.requests if m == "POST" and p == "/api/operation"]


def _self_signed(directory: Path) -> tuple[Path, Path]:
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "powerwall")])
    now = dt.datetime.now(dt.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - dt.timedelta(days=1))
        .not_valid_after(now + dt.timedelta(days=30))
        .sign(key, hashes.SHA256())
    )
    cert_path, key_path = directory / "cert.pem", directory / "key.pem"
    cert_path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    key_path.write_bytes(
        key.private_bytes(
            serialization.Encoding.PEM,
            serialization.PrivateFormat.PKCS8,
            serialization.NoEncryption(),
        )
    )
    return cert_path, key_path


class GatewayStandIn:
    """`with GatewayStandIn() as gw:` — serves on `gw.host` (127.0.0.1:PORT) over HTTPS."""

    def __init__(self, state: GatewayState | None = None) -> None:
        self.state = state or GatewayState()
        self._dir = tempfile.TemporaryDirectory(prefix="rtp-gateway-")
        cert, key = _self_signed(Path(self._dir.name))
        handler = type("Handler", (_Handler,), {"state": self.state})
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        context.load_cert_chain(cert, key)
        self.server.socket = context.wrap_socket(self.server.socket, server_side=True)
        self._thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    @property
    def host(self) -> str:
        """What `powerwall.host` must say."""
        return f"127.0.0.1:{self.server.server_address[1]}"

    def __enter__(self) -> GatewayStandIn:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()
        self._dir.cleanup()


class _Handler(BaseHTTPRequestHandler):
    """The four calls on `state`, the stand-in's (each stand-in serves a subclass naming its
    own); every request is recorded, and answered, under the state's lock."""

    state: ClassVar[GatewayState]

    def _reply(self, status: int, body: Any, cookies: bool = False) -> None:
        data = json.dumps(body).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        if cookies:
            self.send_header("Set-Cookie", COOKIE)
            self.send_header("Set-Cookie", RECORD)
        self.end_headers()
        self.wfile.write(data)

    def _body(self) -> Any:
        length = int(self.headers.get("Content-Length") or 0)
        raw = self.rfile.read(length) if length else b""
        if not raw:
            return None
        try:
            return json.loads(raw)
        except ValueError:
            return raw.decode(errors="replace")

    def _authorised(self) -> bool:
        return "AuthCookie=stand-in" in (self.headers.get("Cookie") or "")

    def do_GET(self) -> None:
        state = self.state
        with state.lock:
            state.requests.append(("GET", self.path, None))
            if not self._authorised():
                self._reply(401, {"error": "login"})
            elif self.path == "/api/system_status/soe":
                self._reply(200, {"percentage": state.soe_percent})
            elif self.path == "/api/operation":
                operation = {
                    "real_mode": state.mode,
                    "backup_reserve_percent": state.reserve_percent,
                }
                self._reply(200, operation)
            elif self.path == "/api/status":
                self._reply(200, {"din": "1232100-00-E--TG000000000000"})
            elif self.path == "/api/meters/aggregates":
                meters = {
                    "site": {"instant_power": state.load_w - state.solar_w},
                    "battery": {"instant_power": 0.0},
                    "load": {"instant_power": state.load_w},
                    "solar": {"instant_power": state.solar_w},
                }
                self._reply(200, meters)
            else:
                self._reply(404, {"error": "not found"})

    def do_POST(self) -> None:
        body = self._body()
        state = self.state
        with state.lock:
            state.requests.append(("POST", self.path, body))
            if self.path == "/api/login/Basic":
                form = body if isinstance(body, str) else ""
                ok = f"password={state.password}" in form
                self._reply(200 if ok else 401, {"token": "t"}, cookies=ok)
            elif self.path == "/api/operation" and self._authorised():
                state.mode = body.get("real_mode", state.mode)
                state.reserve_percent = body.get("backup_reserve_percent", 0)
                self._reply(200, body)
            else:
                self._reply(404, {"error": "not found"})

    def log_message(self, format: str, *args: object) -> None:
        return
