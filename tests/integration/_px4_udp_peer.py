"""Recording peer: the scripted PX4 of ``tests/companion/_px4_fake.py`` on real UDP sockets.

Like PX4 SITL instance i, it binds ``127.0.0.1:<ephemeral>`` and sends to
``127.0.0.1:companion_port`` (the companion listens with ``udpin:127.0.0.1:companion_port``).
A thread runs the fake at about 1 kHz of wall time; everything the companion sends is kept in
``px4.received`` as ``(t_s, message)`` and every HEARTBEAT the peer sends in ``heartbeats``.

Timing is measured, not guessed:

* ``t_s`` of a received message is the *kernel's* arrival time of its datagram
  (``SO_TIMESTAMPNS``), not the time this thread got round to reading it, so a loaded machine
  delaying the peer thread does not show up as jitter of the companion's stream.
* Every peer of a test must share one time base: pass the same ``t0`` (``time.monotonic()``
  value) to all of them; a time measured with one peer (``now()``) is then comparable with the
  stamps of another.
"""

from __future__ import annotations

import os
import random
import select
import socket
import struct
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "companion"))

from _px4_fake import FakePx4, Px4Script  # noqa: E402

_ISSUED: set[int] = set()
_PORT_RANGE = (26000, 32000)


def _port_range() -> tuple[int, int]:
    """Ports below the kernel's ephemeral range: no ``bind(0)`` (ours, the companion's, the
    bridge's GCS endpoint ...) can be handed a port we picked but nobody has bound yet."""
    lo, hi = _PORT_RANGE
    try:
        eph_lo = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        eph_lo = 32768
    if hi > eph_lo:
        hi = eph_lo
        lo = max(1024, min(lo, hi - 2000))
    return lo, hi


def free_udp_port() -> int:
    """A UDP port that is free now, outside the ephemeral range, and never returned before in
    this process (so two peers of one test, or a test and the stragglers of an earlier one, never
    share a port).  The random start keeps parallel test processes apart."""
    lo, hi = _port_range()
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(2000):
        p = rng.randrange(lo, hi)
        if p in _ISSUED:
            continue
        try:
            for host in ("0.0.0.0", "127.0.0.1"):
                with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                    s.bind((host, p))
        except OSError:
            continue
        _ISSUED.add(p)
        return p
    raise OSError(f"no free UDP port in [{lo}, {hi})")


_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
_SCM_TIMESTAMPNS = _SO_TIMESTAMPNS


class UdpPx4Peer:
    def __init__(self, sysid: int, companion_port: int, script: Px4Script | None = None,
                 t0: float | None = None) -> None:
        self.px4 = FakePx4(sysid, script)
        self.companion_port = companion_port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            self._kernel_stamps = True
        except OSError:
            self._kernel_stamps = False
        self.t0 = time.monotonic() if t0 is None else t0
        self.heartbeats: list[tuple[float, int, bool]] = []   # (t, custom_mode, armed)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def now(self) -> float:
        return time.monotonic() - self.t0

    def __enter__(self) -> "UdpPx4Peer":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.sock.close()

    def snapshot(self):
        with self._lock:
            return list(self.px4.received), list(self.heartbeats)

    def _recv(self):
        """(datagram, arrival time on our time base) or None."""
        if not self._kernel_stamps:
            return self.sock.recv(65535), self.now()
        data, anc, _, _ = self.sock.recvmsg(65535, socket.CMSG_SPACE(16))
        now = self.now()
        for level, kind, payload in anc:
            if level == socket.SOL_SOCKET and kind == _SCM_TIMESTAMPNS and len(payload) >= 16:
                sec, nsec = struct.unpack("qq", payload[:16])
                # kernel stamps are CLOCK_REALTIME: map onto our monotonic base
                t = (sec + nsec * 1e-9) - (time.time() - time.monotonic()) - self.t0
                return data, min(t, now)
        return data, now

    def _run(self) -> None:
        px4 = self.px4
        orig_hb = px4._heartbeat

        def heartbeat() -> None:
            orig_hb()
            self.heartbeats.append((px4.t_s, px4.mode.custom_mode, px4.armed))
        px4._heartbeat = heartbeat
        while not self._stop.is_set():
            select.select([self.sock], [], [], 0.001)
            with self._lock:
                while True:
                    try:
                        data, t_arrival = self._recv()
                    except (BlockingIOError, ConnectionRefusedError):
                        break
                    # The fake's own logic runs on its monotonic "now"; the record of what
                    # arrived when carries the kernel arrival time.
                    n0 = len(px4.received)
                    px4.receive(data, self.now())
                    px4.received[n0:] = [(t_arrival, m) for _, m in px4.received[n0:]]
                px4.tick(self.now())
                out = px4.out[:]
                px4.out.clear()
            for frame in out:
                try:
                    self.sock.sendto(frame, ("127.0.0.1", self.companion_port))
                except (BlockingIOError, ConnectionRefusedError):
                    pass
