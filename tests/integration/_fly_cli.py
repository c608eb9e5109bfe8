"""Helpers for the end-to-end tests of the real ``companion fly`` CLI against sim_bridge.

The CLI runs as a subprocess (``python -m companion.cli fly MISSION --connect ...``); the
sim_bridge plant runs in the test process on free UDP ports; a watcher thread polls every
bridge vehicle (armed, height, mode) for the whole run, so "nothing armed" is checked on the
vehicle side, not on what the CLI says.
"""

from __future__ import annotations

import math
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

ROOT = Path(__file__).resolve().parents[2]
FIELD160 = ROOT / "missions" / "field160.yaml"


# --- missions --------------------------------------------------------------------------------

def mission_variant(tmp_path: Path, mutate: Callable[[dict], None] | None = None,
                    name: str = "mission.yaml") -> Path:
    """field160 loaded as YAML, changed by ``mutate(doc)`` in place, written to ``tmp_path``."""
    doc = yaml.safe_load(FIELD160.read_text())
    if mutate is not None:
        mutate(doc)
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def short_mission(doc: dict) -> None:
    """A shorter field160 (a 6 m x 4 m field, one obstacle) so a flight is quick to reach
    the air; everything else (vehicles, formation, safety) as in field160."""
    doc["field"]["boundary_enu_m"] = [[0.0, -3.0], [6.0, -3.0], [6.0, 3.0], [0.0, 3.0]]
    doc["obstacles"] = []
    doc["timing"]["hover_after_takeoff_s"] = 30.0     # stay at working height (SIGINT there)


# --- ports and the bridge --------------------------------------------------------------------

def free_block(n: int, avoid: tuple[int, ...] = ()) -> int:
    """A block of ``n`` free UDP ports (random start, avoids the given blocks' first ports)."""
    from sim_bridge.config import free_udp_port_block

    for _ in range(20):
        p = free_udp_port_block(n)
        if all(abs(p - a) > 2 * n + 4 for a in avoid):
            return p
    raise AssertionError("no free UDP port block")


def bridge_config(mission_path: Path, n_vehicles: int, local_base: int, remote_base: int, *,
                  speed: float = 1.0, sysid_base: int = 1, params: dict | None = None):
    """A BridgeConfig emulating the first ``n_vehicles`` of the mission (starts, home = the
    mission's geodetic origin, wind, inner loop), like ``--sitl`` but on the test's ports."""
    from companion.mission import load_mission
    from sim_bridge.config import BridgeConfig

    m = load_mission(mission_path)
    o = m.field.geodetic_origin
    vs = m.vehicles[:n_vehicles]
    return BridgeConfig(
        n_vehicles=n_vehicles, speed=speed, local_base_port=local_base,
        remote_base_port=remote_base, remote_host="127.0.0.1", bind_host="127.0.0.1",
        gcs_remote_port=None, sysid_base=sysid_base,
        start_pos_enu_m=tuple(tuple(float(c) for c in v.start_enu_m) for v in vs),
        start_yaw_rad=tuple(math.radians(v.start_yaw_deg) for v in vs),
        home_lat_deg=o.lat_deg, home_lon_deg=o.lon_deg, home_alt_amsl_m=o.alt_amsl_m,
        physics_rate_hz=m.autopilot.physics_rate_hz, seed=m.sim.seed,
        wind=m.wind.as_config(), inner_loop=m.autopilot.inner_loop, params=dict(params or {}))


@dataclass
class VehicleTrace:
    ever_armed: bool = False
    max_up_m: float = 0.0
    modes: list = field(default_factory=list)        # (wall time, NavState name) changes
    disarmed_at: float | None = None                 # wall time of the last disarm
    failsafe: bool = False                           # PX4 failsafe flag ever set


class BridgeWatcher:
    """Polls every bridge vehicle at ~100 Hz (wall) in a thread: armed, height, nav mode."""

    def __init__(self, bridge: Any, period_s: float = 0.01) -> None:
        self.bridge = bridge
        self.period_s = period_s
        self.traces = [VehicleTrace() for _ in bridge.vehicles]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="bridge-watcher")

    def __enter__(self) -> "BridgeWatcher":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.sample()
            time.sleep(self.period_s)

    def sample(self) -> None:
        for i, v in enumerate(self.bridge.vehicles):
            tr = self.traces[i]
            com = v.commander
            now = time.time()
            if com.armed:
                tr.ever_armed = True
                tr.disarmed_at = None
            elif tr.ever_armed and tr.disarmed_at is None:
                tr.disarmed_at = now
            tr.failsafe = tr.failsafe or bool(getattr(com, "failsafe", False))
            tr.max_up_m = max(tr.max_up_m, self.height_m(i))
            mode = com.nav.name
            if not tr.modes or tr.modes[-1][1] != mode:
                tr.modes.append((now, mode))

    def height_m(self, i: int) -> float:
        """Height above the vehicle's start [m]."""
        z0 = float(self.bridge.config.start_positions()[i][2])
        return float(self.bridge.fleet.state(i).pos_enu_m[2]) - z0

    def mode_names(self, i: int) -> list[str]:
        return [m for _, m in self.traces[i].modes]

    def first_entry(self, i: int, mode: str, after: float = 0.0) -> float | None:
        """Wall time vehicle ``i`` first entered ``mode`` after ``after``."""
        return next((t for t, m in self.traces[i].modes if m == mode and t >= after), None)

    def armed(self) -> list[bool]:
        return [bool(v.commander.armed) for v in self.bridge.vehicles]

    @property
    def ever_armed(self) -> list[bool]:
        return [t.ever_armed for t in self.traces]

    def wait_until(self, pred: Callable[[], bool], timeout_s: float, what: str) -> None:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if pred():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")


# --- the CLI ---------------------------------------------------------------------------------

def fly_args(mission: Path, urls: list[str], out: Path, extra: tuple[str, ...] = ()) -> list[str]:
    args = [sys.executable, "-m", "companion.cli", "fly", str(mission)]
    for u in urls:
        args += ["--connect", u]
    return args + ["--out", str(out), "--quiet", "--no-plots", *extra]


def start_cli(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(args, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def ensure_stopped(proc: subprocess.Popen) -> None:
    """Leave no CLI behind when a test fails half-way: SIGINT (it lands), then kill."""
    if proc.poll() is not None:
        return
    proc.send_signal(signal.SIGINT)
    try:
        proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


@dataclass
class CliRun:
    returncode: int
    stdout: str
    stderr: str
    wall_s: float

    @property
    def text(self) -> str:
        return self.stdout + "\n" + self.stderr

    def __str__(self) -> str:
        return (f"exit {self.returncode} after {self.wall_s:.1f} s\n--- stdout\n"
                f"{self.stdout[-4000:]}\n--- stderr\n{self.stderr[-4000:]}")


def finish_cli(proc: subprocess.Popen, timeout_s: float, t0: float | None = None) -> CliRun:
    """Wait for the CLI; on timeout kill it and fail (never skip)."""
    t0 = time.monotonic() if t0 is None else t0
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        raise AssertionError(f"companion fly did not exit within {timeout_s:g} s\n"
                             f"--- stdout\n{out[-3000:]}\n--- stderr\n{err[-3000:]}") from None
    return CliRun(proc.returncode, out, err, time.monotonic() - t0)


def run_cli(args: list[str], timeout_s: float) -> CliRun:
    t0 = time.monotonic()
    return finish_cli(start_cli(args), timeout_s, t0)


# --- UDP peers -------------------------------------------------------------------------------

class UdpRelay:
    """Forwards one vehicle's UDP traffic between the bridge and the CLI; ``cut()`` drops
    everything from then on, both ways (the radio link goes silent).

    The bridge sends to ``bridge_side_port`` (its remote port for the vehicle); the relay
    sends that on to ``127.0.0.1:cli_port`` (where the CLI listens with ``udpin``) and returns
    the CLI's replies to the bridge's address.
    """

    def __init__(self, bridge_side_port: int, cli_port: int) -> None:
        self.a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.a.bind(("127.0.0.1", bridge_side_port))
        self.b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.b.bind(("127.0.0.1", 0))
        self.cli_addr = ("127.0.0.1", cli_port)
        self.bridge_addr: tuple[str, int] | None = None
        self.forwarded = [0, 0]           # bridge->cli, cli->bridge
        self.dropped = 0
        self._cut = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="udp-relay")

    def __enter__(self) -> "UdpRelay":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.a.close()
        self.b.close()

    def cut(self) -> None:
        self._cut.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.a, self.b], [], [], 0.05)
            for s in r:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                if self._cut.is_set():
                    self.dropped += 1
                    continue
                try:
                    if s is self.a:
                        self.bridge_addr = addr
                        self.b.sendto(data, self.cli_addr)
                        self.forwarded[0] += 1
                    elif self.bridge_addr is not None:
                        self.a.sendto(data, self.bridge_addr)
                        self.forwarded[1] += 1
                except OSError:
                    pass


class NotPx4Peer:
    """A MAVLink 2 peer that says it is ArduPilot (MAV_AUTOPILOT_ARDUPILOTMEGA = 3) on a
    quadrotor: HEARTBEAT at 2 Hz to ``127.0.0.1:cli_port``; it answers nothing else, and
    records whatever the CLI sends (so the test can see no arm / mode command came)."""

    def __init__(self, sysid: int, cli_port: int, autopilot: int = 3, mav_type: int = 2) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.cli_addr = ("127.0.0.1", cli_port)
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.mav.robust_parsing = True
        self.autopilot = autopilot
        self.mav_type = mav_type
        self.received: list[Any] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="not-px4")

    def __enter__(self) -> "NotPx4Peer":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.sock.close()

    def received_types(self) -> set[str]:
        return {m.get_type() for m in self.received}

    def _run(self) -> None:
        t_next = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= t_next:
                t_next = now + 0.5
                msg = self.mav.heartbeat_encode(self.mav_type, self.autopilot, 81, 0, 3)
                try:
                    self.sock.sendto(msg.pack(self.mav), self.cli_addr)
                except OSError:
                    pass
            r, _, _ = select.select([self.sock], [], [], 0.05)
            if r:
                try:
                    data = self.sock.recv(65535)
                except OSError:
                    continue
                for m in self.mav.parse_buffer(data) or []:
                    self.received.append(m)


# --- what the CLI sent (its .tlogs) ----------------------------------------------------------

COMPANION_SYSID = 250
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400


def tlog_messages(out: Path, types: str | list[str] | None = None) -> list[Any]:
    """Every message (of ``types``, if given) in all ``mavlink-*.tlog`` in ``out``, both ways."""
    from pymavlink import mavutil

    found = []
    for path in sorted(out.glob("mavlink-*.tlog")):
        conn = mavutil.mavlink_connection(str(path))
        try:
            while (msg := conn.recv_match(type=types)) is not None:
                found.append(msg)
        finally:
            conn.close()
    return found


def tlog_sent(out: Path) -> list[Any]:
    """Every message the companion (sysid 250) sent, from all ``mavlink-*.tlog`` in ``out``."""
    return [m for m in tlog_messages(out) if m.get_srcSystem() == COMPANION_SYSID]


def arm_or_mode_commands(out: Path) -> list[str]:
    """Arm and mode-change requests the companion sent (there must be none before arming)."""
    bad = []
    for m in tlog_sent(out):
        t = m.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT") and m.command == MAV_CMD_DO_SET_MODE:
            bad.append(f"{t} DO_SET_MODE to {m.target_system}")
        elif t in ("COMMAND_LONG", "COMMAND_INT") and m.command == MAV_CMD_COMPONENT_ARM_DISARM \
                and m.param1 == 1:
            bad.append(f"{t} ARM to {m.target_system}")
        elif t == "SET_MODE":
            bad.append(f"SET_MODE to {m.target_system}")
    return bad
