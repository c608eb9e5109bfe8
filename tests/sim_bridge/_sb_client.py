"""Test helpers: a sim_bridge on free ports and a small pymavlink client for it.

The client is deliberately independent of the project's own transport code: plain pymavlink
``udpin`` (bind the port PX4 sends to), sysid 255 / compid 190 like the SITL captures.
"""

from __future__ import annotations

import math
import os
import random
import socket
import threading
import time
from contextlib import contextmanager

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.bridge import SimBridge
from sim_bridge.config import BridgeConfig

NAN = math.nan

# Wall-clock limits below only matter when something is broken: they are generous so that a
# loaded CI machine (the bridge thread, the client and pytest share the GIL and the cores)
# never turns a slow answer into a failure.  What the tests assert about *time* is measured in
# simulated time (time_boot_ms on the wire, or ``bridge.t_s``).
RECV_TIMEOUT_S = 15.0
ACK_TIMEOUT_S = 10.0

_ISSUED: set[int] = set()


def _port_range() -> tuple[int, int]:
    """[20000, 26000), below the kernel's ephemeral range (and apart from the integration
    peers' 26000..32000): a port we probed free cannot be handed to some ``bind(0)`` -- the
    bridge's GCS endpoint, MAVSDK, a subprocess -- before our own socket binds it."""
    try:
        eph_lo = int(open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[0])
    except (OSError, ValueError, IndexError):
        eph_lo = 32768
    hi = min(26000, eph_lo)
    return max(1024, min(20000, hi - 2000)), hi


def free_port_block(n: int) -> int:
    """Base p of n consecutive UDP ports free now (wildcard and loopback), outside the ephemeral
    range and never handed out before in this process (an earlier test's stragglers cannot
    reach a later test).  Random start: parallel test processes rarely probe the same block."""
    lo, hi = _port_range()
    rng = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(2000):
        p = rng.randrange(lo, hi - n)
        block = range(p, p + n)
        if any(q in _ISSUED for q in block):
            continue
        try:
            for host in ("0.0.0.0", "127.0.0.1"):
                socks = []
                try:
                    for q in block:
                        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                        socks.append(s)
                        s.bind((host, q))
                finally:
                    for s in socks:
                        s.close()
        except OSError:
            continue
        _ISSUED.update(block)
        return p
    raise OSError(f"no block of {n} free UDP ports in [{lo}, {hi})")


@contextmanager
def running_bridge(n_vehicles: int = 1, speed: float = 5.0, **kw):
    """A started SimBridge on free ports (no GCS link unless asked); stopped on exit.

    Yields only once every client has heard its vehicle's HEARTBEAT: the bridge loop runs, the
    client knows the vehicle's address (pymavlink's ``udpin`` drops what it would send before
    it has heard anyone) and speaks MAVLink 2.
    """
    kw.setdefault("gcs_remote_port", None)
    kw.setdefault("boot_ready_s", 0.5)
    for attempt in range(5):
        local = free_port_block(n_vehicles)
        remote = free_port_block(n_vehicles)
        cfg = BridgeConfig(n_vehicles=n_vehicles, speed=speed, local_base_port=local,
                           remote_base_port=remote, **kw)
        bridge = SimBridge(cfg)
        clients: list[Client] = []
        try:
            bridge.open()
            clients = [Client(remote + i, sysid=cfg.sysid_base + i) for i in range(n_vehicles)]
            break
        except OSError:         # lost a race for a port with another process: new ports
            for c in clients:
                c.close()
            bridge.close()
            if attempt == 4:
                raise
    bridge.start()
    try:
        for c in clients:       # learn the vehicle's address and switch pymavlink to MAVLink 2
            c.wait_heartbeat(RECV_TIMEOUT_S)
        yield bridge, clients
    finally:
        for c in clients:
            c.close()
        bridge.stop()
        assert bridge.error is None, f"bridge loop died: {bridge.error!r}"


class Client:
    """pymavlink client bound to the port one vehicle sends to."""

    def __init__(self, port: int, sysid: int = 1) -> None:
        self.port = port
        self.sysid = sysid
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                               source_component=190, robust_parsing=True)
        # Tests sometimes stop reading for a while; a small kernel buffer would then drop the
        # very ACK they wait for next.
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self._stream_stop = threading.Event()
        self._stream_thread: threading.Thread | None = None
        self.setpoint = None
        self._send_lock = threading.Lock()
        self.window: list = []
        self._last_boot_ms = 0
        self.ack_sim_time_s = 0.0     # vehicle time (last time_boot_ms seen) at the last first-ACK

    @property
    def mav(self):
        """The connection's encoder.  Not cached: pymavlink replaces it when it switches to
        MAVLink 2 on the first MAVLink 2 byte it receives (the first client of a process starts
        on MAVLink 1), and a cached one would keep sending MAVLink 1, never signed."""
        return self.conn.mav

    def close(self) -> None:
        self.stop_stream()
        self.conn.close()

    # --- receive ----------------------------------------------------------------------------

    def recv(self, types=None, timeout_s: float = RECV_TIMEOUT_S, cond=None):
        """First message of ``types`` satisfying ``cond``; raises TimeoutError."""
        deadline = time.monotonic() + timeout_s
        types = [types] if isinstance(types, str) else types
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {types} (cond {cond}) within {timeout_s} s")
            m = self.conn.recv_match(type=types, blocking=True, timeout=min(left, 0.2))
            if m is None or m.get_type() == "BAD_DATA":
                continue
            if cond is None or cond(m):
                return m

    def collect(self, duration_s: float, types=None) -> list:
        """Every message (of ``types``) received during ``duration_s`` of wall time."""
        out = []
        deadline = time.monotonic() + duration_s
        types = [types] if isinstance(types, str) else types
        while time.monotonic() < deadline:
            m = self.conn.recv_match(type=types, blocking=True,
                                     timeout=max(0.0, min(0.1, deadline - time.monotonic())))
            if m is not None and m.get_type() != "BAD_DATA":
                out.append(m)
        return out

    def wait_heartbeat(self, timeout_s: float = RECV_TIMEOUT_S, cond=None):
        return self.recv("HEARTBEAT", timeout_s, cond)

    def sim_time_s(self, timeout_s: float = RECV_TIMEOUT_S) -> float:
        return self.recv("ATTITUDE", timeout_s).time_boot_ms / 1000.0

    def wait_sim_time(self, t_s: float, timeout_s: float = 30.0) -> None:
        self.recv("ATTITUDE", timeout_s, lambda m: m.time_boot_ms / 1000.0 >= t_s)

    def wait_ready(self, timeout_s: float = 2 * RECV_TIMEOUT_S):
        """Heartbeat with system_status STANDBY (preflight checks passed)."""
        return self.wait_heartbeat(timeout_s,
                                   lambda m: m.system_status == mavlink.MAV_STATE_STANDBY)

    # --- send -------------------------------------------------------------------------------

    def command(self, command: int, *params: float, target=None, linger_s: float = 0.25,
                timeout_s: float = ACK_TIMEOUT_S, use_int: bool = False) -> list:
        """Send COMMAND_LONG (or COMMAND_INT); return every ACK for it seen within the window:
        until the first ACK (or ``timeout_s``) plus ``linger_s`` for duplicates."""
        p = list(params) + [0.0] * (7 - len(params))
        ts, tc = target if target is not None else (self.sysid, 1)
        with self._send_lock:
            if use_int:
                x, y = (int(v) if math.isfinite(v) else 0 for v in p[4:6])
                self.mav.command_int_send(ts, tc, 0, command, 0, 0, p[0], p[1], p[2], p[3], x, y,
                                          p[6])
            else:
                self.mav.command_long_send(ts, tc, command, 0, *p)
        acks = []
        self.window = []          # everything else received meanwhile (STATUSTEXT, ...)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            if m.get_type() == "COMMAND_ACK" and m.command == command:
                if not acks:
                    self.ack_sim_time_s = self._last_boot_ms / 1000.0
                acks.append(m)
                deadline = min(deadline, time.monotonic() + linger_s)
            else:
                self.window.append(m)
                self._last_boot_ms = getattr(m, "time_boot_ms", self._last_boot_ms)
        return acks

    def window_texts(self) -> list:
        return [m for m in self.window if m.get_type() == "STATUSTEXT"]

    def command_result(self, command: int, *params: float, **kw) -> int:
        acks = self.command(command, *params, **kw)
        if not acks:
            raise TimeoutError(f"no COMMAND_ACK for {command}")
        return acks[0].result

    def command_result_retried(self, command: int, *params: float, tries: int = 4,
                               timeout_s: float = 3.0, **kw) -> int:
        """Like a GCS: send, and resend when no ACK came (MAVSDK: 1 + 3 retries, with the same
        confirmation field 0 PX4 accepts on a retry).  For tests whose subject is not that the
        very first datagram got through -- a lossy moment (a flood, a full buffer) must not fail
        them.  Returns the first ACK's result; TimeoutError when no try got one."""
        for _ in range(tries):
            acks = self.command(command, *params, timeout_s=timeout_s, **kw)
            if acks:
                return acks[0].result
        raise TimeoutError(f"no COMMAND_ACK for {command} in {tries} tries of {timeout_s} s")

    def set_mode(self, main: int, sub: int = 0) -> int:
        return self.command_result(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def send_attitude(self, q=(1.0, 0.0, 0.0, 0.0), thrust: float = 0.5, type_mask: int = 0x07,
                      rates=(0.0, 0.0, 0.0), target=None) -> None:
        ts, tc = target if target is not None else (self.sysid, 1)
        with self._send_lock:
            self.mav.set_attitude_target_send(0, ts, tc, type_mask, list(q), rates[0], rates[1],
                                              rates[2], thrust)

    def start_stream(self, rate_hz: float = 50.0, **setpoint) -> None:
        """Send SET_ATTITUDE_TARGET at ``rate_hz`` (wall) in a thread; ``update_stream``
        changes it."""
        self.setpoint = dict(setpoint)
        if self._stream_thread is not None:
            return
        self._stream_stop.clear()

        def run():
            period = 1.0 / rate_hz
            nxt = time.monotonic()
            while not self._stream_stop.is_set():
                self.send_attitude(**self.setpoint)
                nxt += period
                time.sleep(max(0.0, nxt - time.monotonic()))

        self._stream_thread = threading.Thread(target=run, daemon=True)
        self._stream_thread.start()

    def update_stream(self, **setpoint) -> None:
        self.setpoint = dict(setpoint)

    def stop_stream(self) -> None:
        self._stream_stop.set()
        if self._stream_thread is not None:
            self._stream_thread.join(2.0)
            self._stream_thread = None

    def param_read(self, name: str | None = None, index: int = -1, timeout_s: float = 1.0):
        """PARAM_VALUE reply or None (PX4 does not answer unknown names)."""
        with self._send_lock:
            self.mav.param_request_read_send(self.sysid, 1, (name or "").encode(), index)
        try:
            return self.recv("PARAM_VALUE", timeout_s,
                             lambda m: (name is None and m.param_index == index) or
                             (name is not None and m.param_id == name))
        except TimeoutError:
            return None
