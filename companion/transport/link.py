"""MAVLink links: one connection string -> one byte transport + codec + .tlog + own HEARTBEAT.

Connection strings (pymavlink-compatible spellings, handled by our own sockets):

===========================  ===============================================================
``udpin:HOST:PORT``          bind HOST:PORT, learn peers from what arrives, send to every peer
                             seen (PX4 SITL: ``udpin:0.0.0.0:14540+i``; mavlink-router server)
``udp:HOST:PORT``            same as ``udpin`` (pymavlink's meaning)
``udpout:HOST:PORT``         send to HOST:PORT from an ephemeral port, receive the replies
``tcp:HOST:PORT``            TCP client (mavlink-router's TCP server, PX4 SITL's TCP port)
``serial:DEVICE[:BAUD]``     serial port, e.g. ``serial:/dev/ttyUSB0:921600`` (TELEM2)
``/dev/...[:BAUD]``          same as ``serial:``; ``,BAUD`` also accepted
===========================  ===============================================================

One link can carry several vehicles (a telemetry radio, mavlink-router): every received message
keeps its source system id and the caller dispatches on it; :attr:`MavLink.seen_systems` tells
which ids were heard.  Nothing opens in the constructor; :meth:`MavLink.connect` does.  A
receive with a timeout raises :class:`LinkTimeoutError`; it never returns ``None``.

Every frame sent and received is appended to an optional ``.tlog`` (8-byte big-endian Unix
time in microseconds + the raw MAVLink frame), the format MAVProxy and
``pymavlink.mavutil.mavlink_connection(path)`` read -- except SETUP_SIGNING, which carries the
signing key in clear and is only counted.

MAVLink 2 signing (:mod:`companion.transport.signing`): with a ``signer`` every frame sent is
signed; with a ``verifier`` every frame received is judged (``msg.signature_verdict``, counted in
:attr:`MavLink.signature_counts`).  A system that has sent one correctly signed frame is trusted
to sign everything: its unsigned or badly signed frames (but RADIO_STATUS and the other
messages the spec lets through unsigned) are dropped from then on and counted in
:attr:`MavLink.signature_drops`.  Systems that never sign (PX4 without signing) are not
filtered: their telemetry arrives as before, marked ``unsigned``.
"""

from __future__ import annotations

import collections
import os
import select
import socket
import struct
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

from companion.errors import CompanionError, LinkTimeoutError
from companion.transport import mavlink_codec as codec
from companion.transport.mavlink_codec import MessageSpec
from companion.transport.signing import UNSIGNED_ALLOWED_MSG_IDS, Verdict

_SETUP_SIGNING = "setup_signing"

#: Source system id of the companion (distinct from vehicles 1..N, QGC 255 and MAVSDK 245).
DEFAULT_COMPANION_SYSID = 250
DEFAULT_COMPANION_COMPID = int(codec.MavComponent.ONBOARD_COMPUTER)

_UDP_RCVBUF_BYTES = 4 * 1024 * 1024


class LinkOpenError(CompanionError, ConnectionError):
    """A connection string is malformed, or its socket / device cannot be opened."""

    def __init__(self, url: str, detail: str) -> None:
        self.url = url
        self.detail = detail
        super().__init__(f"link {url!r}: {detail}")

    def __reduce__(self):
        return (type(self), (self.url, self.detail))


@dataclass(frozen=True, slots=True)
class ConnectionSpec:
    """A parsed connection string."""

    kind: str            # "udpin" | "udpout" | "tcp" | "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600


def parse_connection(url: str) -> ConnectionSpec:
    """Parse a connection string (see module docstring); raise :class:`LinkOpenError` if bad."""
    u = url.strip()
    if "://" in u:                      # MAVSDK spelling udpin://host:port
        u = u.replace("://", ":", 1)
    if u.startswith("/dev/") or u.startswith("serial:") or u.upper().startswith("COM"):
        dev = u[len("serial:"):] if u.startswith("serial:") else u
        dev, _, baud = dev.replace(",", ":").partition(":")
        try:
            return ConnectionSpec("serial", device=dev, baud=int(baud) if baud else 57600)
        except ValueError:
            raise LinkOpenError(url, f"baud rate {baud!r} is not an integer") from None
    kind, _, rest = u.partition(":")
    kind = {"udp": "udpin", "tcpout": "tcp"}.get(kind, kind)
    if kind not in ("udpin", "udpout", "tcp"):
        raise LinkOpenError(url, "expected udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, "
                                 "tcp:HOST:PORT or serial:DEVICE:BAUD")
    host, _, port = rest.rpartition(":")
    if not host or not port:
        raise LinkOpenError(url, f"{kind} needs HOST:PORT")
    try:
        port_n = int(port)
    except ValueError:
        raise LinkOpenError(url, f"port {port!r} is not an integer") from None
    if not 0 <= port_n <= 65535:
        raise LinkOpenError(url, f"port {port_n} outside 0..65535")
    return ConnectionSpec(kind, host=host, port=port_n)


class TlogWriter:
    """Appends frames to a .tlog file: ``>Q`` Unix time [us] + raw MAVLink frame."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._f: Any = None

    def open(self) -> None:
        """Create parent directories and open for appending."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab")

    def write(self, frame: bytes, t_unix_s: float | None = None) -> None:
        """Write one frame stamped with ``t_unix_s`` (default: now)."""
        if self._f is None:
            return
        t = time.time() if t_unix_s is None else t_unix_s
        self._f.write(struct.pack(">Q", int(t * 1e6)) + frame)

    def close(self) -> None:
        """Flush and close."""
        if self._f is not None:
            self._f.close()
            self._f = None


# --- byte transports ----------------------------------------------------------------------------

class _Transport(Protocol):
    def fileno(self) -> int: ...
    def write(self, data: bytes) -> None: ...
    def read_available(self) -> list[bytes]: ...
    def close(self) -> None: ...


class _UdpTransport:
    def __init__(self, spec: ConnectionSpec) -> None:
        self._spec = spec
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, _UDP_RCVBUF_BYTES)
        self.peers: list[tuple[str, int]] = []
        if spec.kind == "udpin":
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((spec.host, spec.port))
        else:
            self._sock.bind(("0.0.0.0", 0))
            self.peers.append((socket.gethostbyname(spec.host), spec.port))
        self._sock.setblocking(False)

    def fileno(self) -> int:
        return self._sock.fileno()

    def write(self, data: bytes) -> None:
        for peer in self.peers:
            try:
                self._sock.sendto(data, peer)
            except (BlockingIOError, ConnectionRefusedError):
                pass  # UDP: a full buffer or an ICMP "port unreachable" drops this datagram

    def read_available(self) -> list[bytes]:
        out: list[bytes] = []
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue
            if self._spec.kind == "udpin" and addr not in self.peers:
                self.peers.append(addr)
            out.append(data)

    def close(self) -> None:
        self._sock.close()


class _TcpTransport:
    def __init__(self, spec: ConnectionSpec, connect_timeout_s: float) -> None:
        self._sock = socket.create_connection((spec.host, spec.port), timeout=connect_timeout_s)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.setblocking(False)

    def fileno(self) -> int:
        return self._sock.fileno()

    def write(self, data: bytes) -> None:
        self._sock.setblocking(True)
        try:
            self._sock.sendall(data)
        finally:
            self._sock.setblocking(False)

    def read_available(self) -> list[bytes]:
        out: list[bytes] = []
        while True:
            try:
                data = self._sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return out
            if not data:
                raise ConnectionError("TCP peer closed the connection")
            out.append(data)

    def close(self) -> None:
        self._sock.close()


class _SerialTransport:
    def __init__(self, spec: ConnectionSpec) -> None:
        import termios
        import tty

        self._fd = os.open(spec.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            tty.setraw(self._fd)
            attrs = termios.tcgetattr(self._fd)
            speed = getattr(termios, f"B{spec.baud}", None)
            if speed is None:
                raise LinkOpenError(f"serial:{spec.device}:{spec.baud}",
                                    f"unsupported baud rate {spec.baud}")
            attrs[4] = attrs[5] = speed
            attrs[2] |= termios.CLOCAL | termios.CREAD
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        except Exception:
            os.close(self._fd)
            raise

    def fileno(self) -> int:
        return self._fd

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._fd, view)
            except BlockingIOError:
                select.select([], [self._fd], [], 0.05)
                continue
            view = view[n:]

    def read_available(self) -> list[bytes]:
        out: list[bytes] = []
        while True:
            try:
                data = os.read(self._fd, 4096)
            except (BlockingIOError, InterruptedError):
                return out
            if not data:
                return out
            out.append(data)

    def close(self) -> None:
        os.close(self._fd)


# --- the link ---------------------------------------------------------------------------------

class Sender(Protocol):
    """What a vehicle lifecycle needs of a link: send one message spec."""

    def send(self, spec: MessageSpec) -> None:
        """Encode and transmit ``spec``."""
        ...


class MavLink:
    """One MAVLink 2 connection (possibly carrying several vehicles).

    Parameters
    ----------
    url : connection string (module docstring).
    source_system, source_component : the companion's own ids (component 191,
        MAV_COMP_ID_ONBOARD_COMPUTER).
    tlog_path : optional .tlog to append both directions to.
    heartbeat_period_s : period of the companion's HEARTBEAT on :meth:`service` [s; clock time].
    signer : optional :class:`~companion.transport.signing.OutgoingSigner` (signs every frame).
    verifier : optional :class:`~companion.transport.signing.SignatureVerifier` (module
        docstring: what happens to the frames it refuses).
    """

    def __init__(self, url: str, *, source_system: int = DEFAULT_COMPANION_SYSID,
                 source_component: int = DEFAULT_COMPANION_COMPID,
                 tlog_path: str | os.PathLike[str] | None = None,
                 heartbeat_period_s: float = 1.0, connect_timeout_s: float = 5.0,
                 signer: Any = None, verifier: Any = None) -> None:
        self.url = url
        self.spec = parse_connection(url)       # fail fast on a malformed string, no I/O
        self.source_system = int(source_system)
        self.source_component = int(source_component)
        self.heartbeat_period_s = float(heartbeat_period_s)
        self._connect_timeout_s = connect_timeout_s
        self._codec = codec.Codec(self.source_system, self.source_component, signer=signer)
        self.verifier = verifier
        self.signing_systems: set[int] = set()      # sent at least one correctly signed frame
        self.signature_counts: collections.Counter[str] = collections.Counter()
        self.signature_drops: collections.Counter[str] = collections.Counter()
        self._tlog = TlogWriter(tlog_path) if tlog_path is not None else None
        self._transport: _Transport | None = None
        self._pending: collections.deque[Any] = collections.deque()
        self._next_heartbeat_s: float | None = None
        self.seen_systems: dict[int, set[int]] = {}
        self.sent_count: collections.Counter[str] = collections.Counter()
        self.received_count: collections.Counter[str] = collections.Counter()
        self.on_send: Callable[[MessageSpec, float], None] | None = None

    # lifecycle
    def connect(self) -> "MavLink":
        """Open the socket / device (and the .tlog); raise :class:`LinkOpenError` on failure."""
        if self._transport is not None:
            return self
        try:
            if self.spec.kind in ("udpin", "udpout"):
                self._transport = _UdpTransport(self.spec)
            elif self.spec.kind == "tcp":
                self._transport = _TcpTransport(self.spec, self._connect_timeout_s)
            else:
                self._transport = _SerialTransport(self.spec)
        except LinkOpenError:
            raise
        except OSError as exc:
            raise LinkOpenError(self.url, f"cannot open: {exc}") from exc
        if self._tlog is not None:
            self._tlog.open()
        return self

    def close(self) -> None:
        """Close the transport and the .tlog (idempotent)."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._tlog is not None:
            self._tlog.close()

    def __enter__(self) -> "MavLink":
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        """True between :meth:`connect` and :meth:`close`."""
        return self._transport is not None

    def fileno(self) -> int:
        """File descriptor for ``select``."""
        return self._require().fileno()

    def _require(self) -> _Transport:
        if self._transport is None:
            raise LinkOpenError(self.url, "not connected (call connect() first)")
        return self._transport

    # sending
    def send(self, spec: MessageSpec) -> None:
        """Encode ``spec`` and transmit it (and log it to the .tlog)."""
        transport = self._require()
        frame = self._codec.encode(spec)
        transport.write(frame)
        if self._tlog is not None and spec[0] != _SETUP_SIGNING:
            self._tlog.write(frame)
        self.sent_count[spec[0]] += 1
        if self.on_send is not None:
            self.on_send(spec, time.monotonic())

    def service(self, now_s: float) -> None:
        """Send the companion HEARTBEAT when due (every ``heartbeat_period_s`` of ``now_s``)."""
        if self._next_heartbeat_s is None or now_s >= self._next_heartbeat_s:
            self.send(codec.encode_heartbeat_companion())
            base = now_s if self._next_heartbeat_s is None else self._next_heartbeat_s
            self._next_heartbeat_s = base + self.heartbeat_period_s
            if self._next_heartbeat_s <= now_s:      # fell far behind: do not burst
                self._next_heartbeat_s = now_s + self.heartbeat_period_s

    # receiving
    def _pump(self) -> None:
        transport = self._require()
        for chunk in transport.read_available():
            t = time.time()
            for msg in self._codec.parse(chunk):
                msg._timestamp = t
                if self.verifier is not None and not self._signature_admits(msg):
                    continue
                src = msg.get_srcSystem()
                self.seen_systems.setdefault(src, set()).add(msg.get_srcComponent())
                self.received_count[msg.get_type()] += 1
                if self._tlog is not None:
                    self._tlog.write(bytes(msg.get_msgbuf()), t)
                self._pending.append(msg)

    def _signature_admits(self, msg: Any) -> bool:
        verdict = self.verifier.check(msg.get_msgbuf())
        msg.signature_verdict = verdict
        self.signature_counts[verdict.value] += 1
        src = msg.get_srcSystem()
        if verdict is Verdict.OK:
            self.signing_systems.add(src)
            return True
        if src in self.signing_systems and msg.get_msgId() not in UNSIGNED_ALLOWED_MSG_IDS:
            self.signature_drops[verdict.value] += 1
            return False
        return True

    def poll(self) -> list[Any]:
        """All messages that have arrived, without blocking (possibly empty)."""
        self._pump()
        out = list(self._pending)
        self._pending.clear()
        return out

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to ``timeout_s`` [s wall] until data arrives; True if something is there."""
        if self._pending:
            return True
        r, _, _ = select.select([self.fileno()], [], [], max(0.0, timeout_s))
        return bool(r)

    def recv(self, timeout_s: float) -> Any:
        """Next message; raise :class:`LinkTimeoutError` after ``timeout_s`` [s wall]."""
        return self.recv_match(lambda m: True, timeout_s, what="message")

    def recv_match(self, predicate: Callable[[Any], bool], timeout_s: float,
                   what: str = "matching message", system_id: int | None = None) -> Any:
        """Next message satisfying ``predicate`` (others are dropped); raises on timeout."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._pump()
            while self._pending:
                msg = self._pending.popleft()
                if predicate(msg):
                    return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise LinkTimeoutError(f"{what} on {self.url}", timeout_s, system_id=system_id)
            select.select([self.fileno()], [], [], remaining)


def wait_any_readable(links: list[MavLink], timeout_s: float) -> None:
    """Block up to ``timeout_s`` [s wall] until any of ``links`` has data."""
    if timeout_s <= 0.0 or not links:
        return
    select.select([lk.fileno() for lk in links], [], [], timeout_s)
