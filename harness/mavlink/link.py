"""The wire: connection URLs, a MAVLink 2 connection (pymavlink's `development` dialect: `common`
and CURRENT_MODE), PX4's custom modes and the few MAVLink constants the harness uses.

URLs are MAVSDK's: `udpin://HOST:PORT` (listen there), `udpout://HOST:PORT` (send there),
`tcpout://HOST:PORT`, `serial:///dev/ttyTHS1:921600`. A `Link` is one socket (or serial port) with
a MAVLink 2 parser; it is safe to send from several threads.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import development as mav  # common, and CURRENT_MODE (PX4 v1.16 sends it)

MAVLink = mav.MAVLink
MAVLinkMessage = Any  # pymavlink's MAVLink_message (untyped)


class LinkError(Exception):
    """A connection that cannot be opened (malformed URL, port in use, no such device)."""


@dataclass(frozen=True)
class Url:
    scheme: str  # udpin, udpout, tcpout, serial
    host: str  # the host, or the serial device
    port: int  # the port, or the serial baud rate

    def __str__(self) -> str:
        if self.scheme == "serial":
            return f"serial://{self.host}:{self.port}"
        return f"{self.scheme}://{self.host}:{self.port}"


SCHEMES = ("udpin", "udpout", "tcpout", "serial")


def parse_url(text: str) -> Url:
    """A MAVSDK connection URL -> Url; raises LinkError naming what is wrong."""
    if "://" not in text:
        raise LinkError(f"{text!r}: not a connection URL (expected e.g. udpin://127.0.0.1:14540)")
    scheme, rest = text.split("://", 1)
    if scheme == "udp":
        scheme = "udpin"
    if scheme not in SCHEMES:
        raise LinkError(f"{text!r}: unknown scheme {scheme!r} (known: {', '.join(SCHEMES)})")
    host, sep, port_s = rest.rpartition(":")
    if not sep or not host or not port_s:
        raise LinkError(f"{text!r}: expected {scheme}://{'DEVICE:BAUD' if scheme == 'serial' else 'HOST:PORT'}")
    try:
        port = int(port_s)
    except ValueError:
        raise LinkError(f"{text!r}: {port_s!r} is not a number") from None
    if scheme != "serial" and not 0 < port < 65536:
        raise LinkError(f"{text!r}: port {port} is out of range 1..65535")
    if scheme == "serial" and port <= 0:
        raise LinkError(f"{text!r}: baud rate must be > 0")
    if scheme != "serial":
        try:
            socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
        except OSError:
            raise LinkError(f"{text!r}: cannot resolve host {host!r}") from None
    return Url(scheme, host, port)


class Link:
    """One MAVLink 2 endpoint. `recv(timeout_s)` returns the parsed messages that arrived;
    `send(msg)` packs with this link's system/component id; `write(raw)` sends bytes as they are."""

    def __init__(self, url: Url, source_system: int, source_component: int) -> None:
        self.url = url
        self.mav = MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self.mav.robust_parsing = True
        self._lock = threading.Lock()
        self._peer: tuple[str, int] | None = None
        self._serial: Any = None
        self._sock: socket.socket | None = None
        self.bytes_in = 0
        self.bytes_out = 0
        try:
            if url.scheme == "udpin":
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._sock.bind((url.host, url.port))
            elif url.scheme == "udpout":
                self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._sock.bind(("127.0.0.1" if url.host.startswith("127.") else "0.0.0.0", 0))
                self._peer = (socket.gethostbyname(url.host), url.port)
            elif url.scheme == "tcpout":
                self._sock = socket.create_connection((url.host, url.port), timeout=3.0)
            else:
                try:
                    import serial  # type: ignore[import-untyped]
                except ImportError:
                    raise LinkError(
                        f"{url}: serial links need pyserial (install the 'vehicle' extra: pip install -e '.[vehicle]')"
                    ) from None
                self._serial = serial.Serial(url.host, url.port, timeout=0)
        except OSError as e:
            raise LinkError(f"{url}: cannot open: {e.strerror or e}") from None

    @property
    def source_system(self) -> int:
        return int(self.mav.srcSystem)

    @property
    def peer(self) -> tuple[str, int] | None:
        return self._peer

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else self._serial.fileno()

    def recv_bytes(self, timeout_s: float) -> bytes:
        if self._serial is not None:
            data = self._serial.read(4096)
            if not data:
                time.sleep(timeout_s)
            return bytes(data)
        assert self._sock is not None
        self._sock.settimeout(timeout_s if timeout_s > 0 else 0.0)
        try:
            if self.url.scheme == "tcpout":
                data = self._sock.recv(65536)
            else:
                data, addr = self._sock.recvfrom(65536)
                if self.url.scheme == "udpin":
                    self._peer = addr
        except (TimeoutError, BlockingIOError):
            return b""
        except OSError:
            return b""
        self.bytes_in += len(data)
        return data

    def parse(self, data: bytes) -> list[MAVLinkMessage]:
        if not data:
            return []
        try:
            return list(self.mav.parse_buffer(data) or [])
        except mav.MAVError:
            return []

    def recv(self, timeout_s: float) -> list[MAVLinkMessage]:
        return self.parse(self.recv_bytes(timeout_s))

    def write(self, raw: bytes) -> None:
        with self._lock:
            try:
                if self._serial is not None:
                    self._serial.write(raw)
                elif self.url.scheme == "tcpout":
                    assert self._sock is not None
                    self._sock.sendall(raw)
                elif self._peer is not None:
                    assert self._sock is not None
                    self._sock.sendto(raw, self._peer)
                else:
                    return  # udpin before the peer spoke: nowhere to send yet
            except OSError:
                return
            self.bytes_out += len(raw)

    def send(self, msg: MAVLinkMessage) -> None:
        with self._lock:
            raw = msg.pack(self.mav)
        self.write(raw)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
        if self._serial is not None:
            self._serial.close()


# --- PX4's custom modes (custom_mode = main << 16 | sub << 24) -----------------------------------

PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
MODES = {  # our name -> (main, sub)
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0),
    "ACRO": (5, 0), "HOLD": (4, 3), "TAKEOFF": (4, 2), "LAND": (4, 6), "RTL": (4, 5), "MISSION": (4, 4),
    "READY": (4, 1),
}  # fmt: skip


def px4_custom_mode(name: str) -> int:
    main, sub = MODES[name]
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for name, (m, s) in MODES.items():
        if m == main and (s == sub or (m != 4 and s == 0)):
            return name
    return f"UNKNOWN({main}.{sub})"


def mode_from_set_mode(main: int, sub: int) -> str | None:
    for name, (m, s) in MODES.items():
        if m == main and (m != 4 or s == sub):
            return name
    return None


# --- parameters: PX4 sends INT32 bytewise in the float field --------------------------------------

PARAM_INT32 = mav.MAV_PARAM_TYPE_INT32
PARAM_REAL32 = mav.MAV_PARAM_TYPE_REAL32


def param_to_wire(value: float | int, ptype: int, bytewise: bool = True) -> float:
    if ptype == PARAM_INT32 and bytewise:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def param_from_wire(value: float, ptype: int, bytewise: bool = True) -> float | int:
    if ptype == PARAM_INT32:
        if bytewise:
            return int(struct.unpack("<i", struct.pack("<f", value))[0])
        return round(value)
    return float(value)


def param_name(raw: str | bytes) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0]
