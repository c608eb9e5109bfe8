"""Recording peer: the scripted PX4 of ``tests/companion/_px4_fake.py`` on real UDP sockets.

Like PX4 SITL instance i, it binds ``127.0.0.1:peer_port`` and sends to
``127.0.0.1:companion_port`` (the companion listens with ``udpin:127.0.0.1:companion_port``).
A thread runs the fake at about 1 kHz of wall time; everything the companion sends is kept in
``px4.received`` as ``(t_s, message)`` and every HEARTBEAT the peer sends in ``heartbeats``.
"""

from __future__ import annotations

import select
import socket
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "companion"))

from _px4_fake import FakePx4, Px4Script  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class UdpPx4Peer:
    def __init__(self, sysid: int, companion_port: int, script: Px4Script | None = None) -> None:
        self.px4 = FakePx4(sysid, script)
        self.companion_port = companion_port
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.t0 = time.monotonic()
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
        self._thread.join(timeout=2.0)
        self.sock.close()

    def snapshot(self):
        with self._lock:
            return list(self.px4.received), list(self.heartbeats)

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
                        data = self.sock.recv(65535)
                    except (BlockingIOError, ConnectionRefusedError):
                        break
                    px4.receive(data, self.now())
                px4.tick(self.now())
                out = px4.out[:]
                px4.out.clear()
            for frame in out:
                try:
                    self.sock.sendto(frame, ("127.0.0.1", self.companion_port))
                except (BlockingIOError, ConnectionRefusedError):
                    pass
