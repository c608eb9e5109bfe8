"""UDP MAVLink endpoint of one vehicle link (PX4 SITL port layout).

PX4's ``Mavlink::init_udp`` binds ``INADDR_ANY:<local>`` and sends to ``127.0.0.1:<remote>``
from the start; the first datagram received latches the partner address once (never
re-latched).  This endpoint does the same.  The socket is opened in ``open()``, never in the
constructor.  Encoding uses pymavlink's MAVLink 2 codec with no file (``pack`` + ``sendto``).

Receive robustness: every datagram is parsed on its own; bad CRC, garbage bytes, unknown
message ids, decode errors, truncated packets and datagrams over the per-poll budget (floods)
are counted per reason in ``stats`` and never raise.
"""

from __future__ import annotations

import errno
import socket
from collections import Counter
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

if TYPE_CHECKING:
    from sim_bridge.autopilot.signing_gate import SigningGate

_LOCALHOST = ("127.0.0.1", "::1", "localhost")


class UdpEndpoint:
    """Non-blocking UDP socket + MAVLink codec for one link of one vehicle."""

    def __init__(self, name: str, local_port: int, remote_host: str, remote_port: int,
                 sysid: int, compid: int = 1, bind_host: str = "0.0.0.0",
                 max_datagrams_per_poll: int = 256, max_datagram_bytes: int = 1400) -> None:
        self.name = name
        self.local_port = local_port
        self.remote = (remote_host, remote_port)
        self.bind_host = bind_host
        self.sysid = sysid
        self.compid = compid
        self.max_datagrams_per_poll = max_datagrams_per_poll
        self.max_datagram_bytes = max_datagram_bytes
        self.stats: Counter = Counter()
        self.partner_latched = False
        # MAVLink 2 signing of what this link sends: the vehicle's SigningGate (signs while it
        # is keyed) and this link's id (PX4: the MAVLink instance number).
        self.signing: SigningGate | None = None
        self.link_id = 0
        self._sock: socket.socket | None = None
        self._enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser = self._new_parser()

    @staticmethod
    def _new_parser():
        p = mavlink.MAVLink(None)
        p.robust_parsing = True
        return p

    # --- lifecycle --------------------------------------------------------------------------

    def open(self) -> None:
        """Bind the non-blocking UDP socket (no-op if open); OSError names the link and port."""
        if self._sock is not None:
            return
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.bind_host, self.local_port))
        except OSError as err:
            s.close()
            raise OSError(err.errno, f"{self.name}: cannot bind UDP {self.bind_host}:"
                                     f"{self.local_port}: {err.strerror}") from err
        s.setblocking(False)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.local_port = s.getsockname()[1]
        self._sock = s

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def fileno(self) -> int:
        """Return the socket's file descriptor for a selector, -1 while closed."""
        return self._sock.fileno() if self._sock is not None else -1

    # --- send -------------------------------------------------------------------------------

    def _sign_next(self) -> None:
        signer = self.signing.outgoing(self.link_id) if self.signing is not None else None
        if signer is not None:
            signer.prepare(self._enc)
        else:
            self._enc.signing.sign_outgoing = False

    def send(self, msg) -> None:
        """Encode (MAVLink 2, own sysid/compid, per-link sequence) and send to the partner."""
        enc = self._enc
        try:
            self._sign_next()
            buf = msg.pack(enc)
        except Exception:                                   # noqa: BLE001 - count, never raise
            self.stats["tx_encode_error"] += 1
            return
        enc.seq = (enc.seq + 1) & 0xFF
        self.send_bytes(buf)

    def send_many(self, msgs) -> None:
        """Encode ``msgs`` and send them packed into as few datagrams as fit ``max_datagram_bytes``.

        PX4 does the same: its UDP transport collects a loop iteration's messages in one network
        buffer before ``sendto`` (MAVLink parsers take several packets per datagram).
        """
        enc = self._enc
        limit = self.max_datagram_bytes
        parts: list[bytes] = []
        size = 0
        for msg in msgs:
            try:
                self._sign_next()
                buf = msg.pack(enc)
            except Exception:                               # noqa: BLE001 - count, never raise
                self.stats["tx_encode_error"] += 1
                continue
            enc.seq = (enc.seq + 1) & 0xFF
            if size + len(buf) > limit and parts:
                self.send_bytes(b"".join(parts), len(parts))
                parts, size = [], 0
            parts.append(buf)
            size += len(buf)
        if parts:
            self.send_bytes(b"".join(parts), len(parts))

    def send_bytes(self, buf: bytes, n_packets: int = 1) -> None:
        """Send one datagram holding ``n_packets`` packets; failures are counted, not raised."""
        if self._sock is None:
            return
        try:
            self._sock.sendto(buf, self.remote)
            self.stats["tx_packets"] += n_packets
        except BlockingIOError:
            self.stats["tx_dropped_buffer_full"] += 1
        except OSError as err:
            if err.errno not in (errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH):
                self.stats["tx_error"] += 1
            else:
                self.stats["tx_unreachable"] += 1

    # --- receive ----------------------------------------------------------------------------

    def poll(self) -> list:
        """All valid messages from the pending datagrams (bounded per call)."""
        out: list = []
        sock = self._sock
        if sock is None:
            return out
        n = 0
        while n < self.max_datagrams_per_poll:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except OSError:
                self.stats["rx_socket_error"] += 1
                return out
            n += 1
            if not self.partner_latched:
                self.remote = (addr[0], addr[1])
                self.partner_latched = True
            self._parse(data, out)
        # Budget exhausted: a flood.  Drop (and count) what is still queued, bounded.
        dropped = 0
        while dropped < 16 * self.max_datagrams_per_poll:
            try:
                sock.recvfrom(65535)
            except OSError:
                break
            dropped += 1
        self.stats["rx_flood_dropped"] += dropped
        return out

    def _parse(self, data: bytes, out: list) -> None:
        st = self.stats
        st["rx_datagrams"] += 1
        p = self._parser
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:                                   # noqa: BLE001 - count, never raise
            st["rx_decode_error"] += 1
            self._parser = self._new_parser()
            return
        for m in msgs:
            if isinstance(m, mavlink.MAVLink_bad_data):
                reason = str(getattr(m, "reason", ""))
                if "CRC" in reason:
                    st["rx_bad_crc"] += 1
                elif "prefix" in reason.lower():
                    st["rx_garbage_bytes"] += len(m.data)
                else:
                    st["rx_decode_error"] += 1
            elif isinstance(m, mavlink.MAVLink_unknown):
                st["rx_unknown_msg_id"] += 1
            else:
                st["rx_packets"] += 1
                out.append(m)
        if p.buf_len() > 0:
            # A datagram ends inside a packet: truncated.  Start the next datagram clean.
            st["rx_truncated"] += 1
            self._parser = self._new_parser()
