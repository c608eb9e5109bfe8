"""Real PX4 SITL (SIH, no Gazebo) for the opt-in ``tests_px4`` tier: start, prepare, stop.

Nothing of PX4 lives in this repository: the tier is given a ``px4_sitl_default`` build
directory (``--px4-build`` / ``PX4_SITL_BUILD``, see README.md) and runs its ``bin/px4``.

:class:`Px4Fleet` starts N SIH instances (instance i: MAV_SYS_ID i+1, offboard link sending to
UDP 14540+i, PX4 listening on 14580+i), each in its own temporary working directory and its own
process group, with its home at a given geodetic position (``PX4_HOME_LAT/LON/ALT``, which rcS
maps to SIH_LOC_*).  :meth:`Px4Fleet.prepare` then waits, on each instance's offboard port,
until the vehicle is ready to arm (HEARTBEAT system_status STANDBY and the SYS_STATUS
PREARM_CHECK health bit) and sets parameters with PARAM_SET, each confirmed by its PARAM_VALUE
echo and a read-back.  The helper sends no HEARTBEAT (it is not a GCS) and closes its sockets
before the companion binds the same ports.  :meth:`Px4Fleet.stop` sends SIGTERM to every
instance's process group, SIGKILL after a grace period, and checks nothing is left; it also
runs at interpreter exit, so no px4 process outlives the test session.
"""

from __future__ import annotations

import atexit
import math
import os
import shutil
import signal
import socket
import struct
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: The F450 of the paper as SIH parameters (docs/px4-sitl.md): SIH's default airframe is
#: 1.0 kg, 4 x 5 N, drag 1.0 N s/m.  All REAL32; SIH reads them at run time.
F450_SIH_PARAMS: dict[str, float] = {
    "SIH_MASS": 1.6,
    "SIH_T_MAX": 8.0,
    "SIH_KDV": 0.25,
    "SIH_IXX": 0.0232,
    "SIH_IYY": 0.0249,
    "SIH_IZZ": 0.0342,
    "SIH_L_ROLL": 0.2,
    "SIH_L_PITCH": 0.2,
}

OFFBOARD_REMOTE_BASE = 14540      # PX4 instance i sends its onboard link to 14540 + i
OFFBOARD_LOCAL_BASE = 14580       # ... and listens on 14580 + i
HELPER_SYSID, HELPER_COMPID = 254, 190

MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_MODE_FLAG_SAFETY_ARMED = 0x80
MAV_SYS_STATUS_PREARM_CHECK = 0x10000000
MAV_PARAM_TYPE_REAL32 = 9
PX4_MAIN_MODE_OFFBOARD = 6
EARTH_M_PER_DEG = 111320.0

_LIVE: set["Px4Fleet"] = set()


class Px4SitlError(AssertionError):
    """PX4 SITL could not be started or prepared (the message says which instance and why)."""


def home_from_enu(lat0_deg: float, lon0_deg: float, east_m: float, north_m: float
                  ) -> tuple[float, float]:
    """Geodetic position ``east_m`` / ``north_m`` from (lat0, lon0) (the flat-earth formula of
    a flat earth; ~mm error over a field)."""
    lat = lat0_deg + north_m / EARTH_M_PER_DEG
    lon = lon0_deg + east_m / (EARTH_M_PER_DEG * math.cos(math.radians(lat0_deg)))
    return lat, lon


def check_build(build: str | os.PathLike[str]) -> Path:
    """``build`` as a Path if it is a px4_sitl_default build dir (bin/px4 + etc/), else raise."""
    b = Path(build).expanduser().resolve()
    px4 = b / "bin" / "px4"
    if not (px4.is_file() and os.access(px4, os.X_OK)):
        raise Px4SitlError(f"{b}: no executable bin/px4 (expected a PX4 build directory "
                           "such as .../PX4-Autopilot/build/px4_sitl_default)")
    if not (b / "etc" / "init.d-posix" / "rcS").is_file():
        raise Px4SitlError(f"{b}: no etc/init.d-posix/rcS (not a posix SITL build)")
    return b


def _port_free(port: int, host: str = "0.0.0.0") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


@dataclass
class Px4Instance:
    """One running ``bin/px4``."""

    index: int
    home_lat_deg: float
    home_lon_deg: float
    home_alt_m: float
    workdir: Path
    proc: subprocess.Popen | None = None
    log_path: Path | None = None
    heartbeat: Any = None                   # last HEARTBEAT seen by the helper
    params_set: dict[str, float] = field(default_factory=dict)
    t_start: float = 0.0
    t_ready_s: float | None = None          # seconds from start to ready-to-arm

    @property
    def sysid(self) -> int:
        return self.index + 1

    @property
    def companion_port(self) -> int:
        """Where this instance's offboard link sends (the companion binds it: udpin)."""
        return OFFBOARD_REMOTE_BASE + self.index

    @property
    def url(self) -> str:
        return f"udpin:0.0.0.0:{self.companion_port}"

    def log_tail(self, n: int = 40) -> str:
        if self.log_path is None or not self.log_path.exists():
            return "(no log)"
        lines = self.log_path.read_text(errors="replace").splitlines()
        return "\n".join(lines[-n:])

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None


class _Mav:
    """A pymavlink endpoint on one offboard port (bound while the helper uses it)."""

    def __init__(self, port: int) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("0.0.0.0", port))
        self.sock.settimeout(0.2)
        self.mav = mavlink2.MAVLink(None, srcSystem=HELPER_SYSID, srcComponent=HELPER_COMPID)
        self.mav.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.port = port

    def close(self) -> None:
        self.sock.close()

    def recv(self, timeout_s: float) -> list[Any]:
        out: list[Any] = []
        t_end = time.monotonic() + timeout_s
        while not out and time.monotonic() < t_end:
            try:
                data, addr = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            self.peer = addr
            out.extend(self.mav.parse_buffer(data) or [])
        return out

    def send(self, msg: Any) -> None:
        if self.peer is None:
            raise Px4SitlError(f"port {self.port}: nothing heard from PX4 yet")
        self.sock.sendto(msg.pack(self.mav), self.peer)


class Px4Fleet:
    """N PX4 SIH instances (see module docstring).

    Parameters
    ----------
    build : the px4_sitl_default build directory.
    homes : (lat, lon, alt AMSL) per instance, instance i = homes[i].
    model : PX4_SIM_MODEL (``sihsim_quadx``).
    keep_dir : where to copy the instances' logs on stop (None: not kept).
    """

    def __init__(self, build: str | os.PathLike[str], homes: list[tuple[float, float, float]],
                 *, model: str = "sihsim_quadx", keep_dir: str | os.PathLike[str] | None = None,
                 extra_env: dict[str, str] | None = None) -> None:
        self.build = check_build(build)
        self.model = model
        self.keep_dir = Path(keep_dir) if keep_dir is not None else None
        self.extra_env = dict(extra_env or {})
        self._root = Path(tempfile.mkdtemp(prefix="px4-sitl-"))
        self.instances = [Px4Instance(i, lat, lon, alt, self._root / f"instance_{i}")
                          for i, (lat, lon, alt) in enumerate(homes)]
        self.stopped = False

    # --- start / stop ------------------------------------------------------------------------
    def start(self) -> "Px4Fleet":
        """Launch every instance (after checking its ports are free)."""
        for inst in self.instances:
            for port, who in ((inst.companion_port, "the companion's offboard port"),
                              (OFFBOARD_LOCAL_BASE + inst.index, "PX4's offboard port")):
                if not _port_free(port):
                    raise Px4SitlError(
                        f"UDP {port} ({who} of PX4 instance {inst.index}) is in use: another "
                        "PX4 SITL or companion is running on this machine; stop it first")
        _LIVE.add(self)
        env = {k: v for k, v in os.environ.items()
               if not k.startswith("PX4_") or k == "PX4_SITL_BUILD"}
        for inst in self.instances:
            inst.workdir.mkdir(parents=True, exist_ok=True)
            inst.log_path = inst.workdir / "out.log"
            e = dict(env, PX4_SIM_MODEL=self.model, PX4_SIMULATOR="sihsim",
                     PX4_HOME_LAT=f"{inst.home_lat_deg:.9f}",
                     PX4_HOME_LON=f"{inst.home_lon_deg:.9f}",
                     PX4_HOME_ALT=f"{inst.home_alt_m:.3f}", **self.extra_env)
            with open(inst.log_path, "wb") as log:
                inst.proc = subprocess.Popen(
                    [str(self.build / "bin" / "px4"), "-d", "-i", str(inst.index),
                     str(self.build / "etc")],
                    cwd=inst.workdir, env=e, stdin=subprocess.DEVNULL, stdout=log,
                    stderr=subprocess.STDOUT, start_new_session=True)
            inst.t_start = time.monotonic()
        return self

    def stop(self, grace_s: float = 10.0) -> list[str]:
        """SIGTERM every instance's process group, SIGKILL what is left after ``grace_s``;
        returns a list of problems (empty: every px4 process is gone).  Idempotent."""
        problems: list[str] = []
        if self.stopped:
            return problems
        self.stopped = True
        procs = [inst.proc for inst in self.instances if inst.proc is not None]
        for p in procs:
            _killpg(p.pid, signal.SIGTERM)
        t_end = time.monotonic() + grace_s
        for p in procs:
            try:
                p.wait(timeout=max(0.1, t_end - time.monotonic()))
            except subprocess.TimeoutExpired:
                problems.append(f"px4 pid {p.pid} ignored SIGTERM for {grace_s:g} s; killed")
        for p in procs:                         # whatever is left in the groups (rcS, clients)
            _killpg(p.pid, signal.SIGKILL)
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                problems.append(f"px4 pid {p.pid} survived SIGKILL")
        time.sleep(0.2)
        for p in procs:
            if _group_alive(p.pid):
                problems.append(f"process group {p.pid} still has processes after SIGKILL")
        if self.keep_dir is not None:
            self.keep_dir.mkdir(parents=True, exist_ok=True)
            for inst in self.instances:
                if inst.log_path is not None and inst.log_path.exists():
                    shutil.copy(inst.log_path, self.keep_dir / f"px4-{inst.index}.log")
        shutil.rmtree(self._root, ignore_errors=True)
        _LIVE.discard(self)
        return problems

    def __enter__(self) -> "Px4Fleet":
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def pids(self) -> list[int]:
        return [inst.proc.pid for inst in self.instances if inst.proc is not None]

    def urls(self) -> list[str]:
        return [inst.url for inst in self.instances]

    def _check_alive(self, inst: Px4Instance) -> None:
        if not inst.alive():
            rc = inst.proc.returncode if inst.proc is not None else None
            raise Px4SitlError(f"PX4 instance {inst.index} exited (status {rc}); end of its "
                               f"log:\n{inst.log_tail()}")

    # --- readiness and parameters ------------------------------------------------------------
    def prepare(self, params: dict[str, float] | None = None, ready_timeout_s: float = 90.0,
                ) -> "Px4Fleet":
        """Wait until every instance is ready to arm, then PARAM_SET ``params`` on each."""
        for inst in self.instances:
            mav = _Mav(inst.companion_port)
            try:
                self._wait_ready(inst, mav, ready_timeout_s)
                if params:
                    self._set_params(inst, mav, params)
            finally:
                mav.close()
        return self

    def _wait_ready(self, inst: Px4Instance, mav: _Mav, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        standby = prearm = position = False
        while time.monotonic() < t_end:
            self._check_alive(inst)
            for m in mav.recv(0.5):
                if m.get_srcSystem() != inst.sysid:
                    continue
                t = m.get_type()
                if t == "HEARTBEAT" and m.get_srcComponent() == 1:
                    inst.heartbeat = m
                    standby = m.system_status == MAV_STATE_STANDBY
                elif t == "SYS_STATUS":
                    prearm = bool(m.onboard_control_sensors_health & MAV_SYS_STATUS_PREARM_CHECK)
                elif t == "GLOBAL_POSITION_INT":
                    position = m.lat != 0 or m.lon != 0
            if standby and prearm and position:
                inst.t_ready_s = time.monotonic() - inst.t_start
                return
        hb = inst.heartbeat
        raise Px4SitlError(
            f"PX4 instance {inst.index} (sysid {inst.sysid}) not ready to arm after "
            f"{timeout_s:g} s on UDP {inst.companion_port}: STANDBY {standby}, PREARM_CHECK "
            f"{prearm}, global position {position}, last HEARTBEAT "
            f"{None if hb is None else (hb.system_status, hex(hb.custom_mode))}; end of its "
            f"log:\n{inst.log_tail()}")

    def _set_params(self, inst: Px4Instance, mav: _Mav, params: dict[str, float],
                    attempts: int = 5) -> None:
        for name, value in params.items():
            want = _f32(value)
            echo = None
            for _ in range(attempts):
                self._check_alive(inst)
                mav.send(mav.mav.param_set_encode(inst.sysid, 1, name.encode(), float(value),
                                                  MAV_PARAM_TYPE_REAL32))
                echo = self._wait_param(mav, inst, name, 1.0)
                if echo is not None and _f32(echo.param_value) == want:
                    break
            if echo is None or _f32(echo.param_value) != want:
                raise Px4SitlError(
                    f"PX4 instance {inst.index}: PARAM_SET {name}={value:g} not confirmed "
                    f"(last echo {None if echo is None else echo.param_value})")
            if echo.param_type != MAV_PARAM_TYPE_REAL32:
                raise Px4SitlError(f"PX4 instance {inst.index}: {name} is type "
                                   f"{echo.param_type}, expected REAL32")
            # read back, independently of the echo
            back = None
            for _ in range(attempts):
                mav.send(mav.mav.param_request_read_encode(inst.sysid, 1, name.encode(), -1))
                back = self._wait_param(mav, inst, name, 1.0)
                if back is not None:
                    break
            if back is None or _f32(back.param_value) != want:
                raise Px4SitlError(f"PX4 instance {inst.index}: {name} reads back "
                                   f"{None if back is None else back.param_value}, set {value:g}")
            inst.params_set[name] = back.param_value

    def _wait_param(self, mav: _Mav, inst: Px4Instance, name: str, timeout_s: float) -> Any:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for m in mav.recv(0.2):
                if m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == inst.sysid:
                    pid = m.param_id
                    if isinstance(pid, bytes):
                        pid = pid.decode(errors="replace")
                    if pid.rstrip("\x00") == name:
                        return m
        return None

    # --- after a flight ----------------------------------------------------------------------
    def observe(self, duration_s: float = 2.5) -> list[Any]:
        """Each instance's last HEARTBEAT over ``duration_s`` (bind its offboard port again;
        call only when nothing else holds it).  None for an instance that said nothing."""
        out = []
        for inst in self.instances:
            self._check_alive(inst)
            mav = _Mav(inst.companion_port)
            last = None
            try:
                t_end = time.monotonic() + duration_s
                while time.monotonic() < t_end:
                    for m in mav.recv(0.3):
                        if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == inst.sysid \
                                and m.get_srcComponent() == 1:
                            last = m
            finally:
                mav.close()
            out.append(last)
        return out


def heartbeat_armed(hb: Any) -> bool:
    return bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


def heartbeat_offboard(hb: Any) -> bool:
    """PX4 main mode (custom_mode bits 16..23) is OFFBOARD."""
    return ((hb.custom_mode >> 16) & 0xFF) == PX4_MAIN_MODE_OFFBOARD


def _killpg(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def group_members(pgid: int) -> list[int]:
    """Live (non-zombie) processes of process group ``pgid`` (from /proc)."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()     # after "pid (comm) "
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.append(int(d.name))
    return out


def _group_alive(pgid: int) -> bool:
    return bool(group_members(pgid))


@atexit.register
def _stop_all() -> None:            # a crashed / interrupted session leaves no px4 behind
    for fleet in list(_LIVE):
        fleet.stop(grace_s=3.0)
