"""Configuration of a ``SimBridge`` run (frozen, validated), and its JSON file form.

A plant configuration file (``python -m sim_bridge --config FILE``) is the JSON object of
:meth:`BridgeConfig.to_dict`.  The plant does not read missions: the companion maps a mission
to this configuration (``companion.plant``, ``companion sitl-config``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from flightcore.errors import ConfigError
from flightcore.vehicle import QuadrotorParams

# PX4 SIH default home (SIH_LOC_LAT0 / LON0 / H0).
PX4_SIH_HOME = (47.397742, 8.545594, 489.4)


@dataclass(frozen=True)
class BridgeConfig:
    """Everything a bridge run needs; defaults reproduce PX4 SITL's port layout.

    Vehicle i has sysid ``sysids[i]`` (default ``sysid_base + i``), compid 1, binds
    ``local_base_port + i`` and sends to
    ``remote_host:remote_base_port + i`` (clients: ``udpin:0.0.0.0:14540+i``).  With
    ``gcs_remote_port`` set, each vehicle also has a GCS link bound to
    ``gcs_local_base_port + i`` (0: any free port) sending to that port (QGC listens on 14550).
    """

    n_vehicles: int = 1
    speed: float = 1.0                 # simulated seconds per wall second; math.inf: unpaced
    lockstep: bool = False
    lockstep_period_s: float = 0.01    # control period the lockstep waits on [s; sim]
    lockstep_timeout_s: float = 0.25   # wall time to wait for a period's setpoints [s]
    lockstep_idle_speed: float = 1.0   # lockstep pace while no vehicle streams setpoints
    # Strict lockstep (one client flies every vehicle, e.g. `companion fly --sitl --lockstep`):
    # from the first period boundary after t = 0 on, every vehicle is waited for, streaming or
    # not -- so time stays at that boundary until each vehicle's first setpoint arrived (up to
    # ``lockstep_start_timeout_s`` of wall time) and the whole run, pre-flight included, is
    # paced by the client.  The client must stream in every phase.
    lockstep_strict: bool = False
    lockstep_start_timeout_s: float = 60.0   # strict: wall time to wait for a first setpoint
    record_setpoint_arrivals: bool = False   # keep wall arrival times (setpoint jitter bench)
    local_base_port: int = 14580
    remote_base_port: int = 14540
    remote_host: str = "127.0.0.1"
    bind_host: str = "0.0.0.0"
    gcs_remote_port: int | None = 14550
    gcs_local_base_port: int = 18570
    sysid_base: int = 1
    sysids: tuple[int, ...] | None = None     # one per vehicle, any order; None: sysid_base + i
    start_pos_enu_m: tuple[tuple[float, float, float], ...] | None = None
    start_yaw_rad: tuple[float, ...] | None = None
    local_origin_enu_m: tuple[tuple[float, float, float], ...] | None = None  # default: start
    start_spacing_m: float = 3.0       # default starts: a line along North, 3 m apart
    home_lat_deg: float = PX4_SIH_HOME[0]
    home_lon_deg: float = PX4_SIH_HOME[1]
    home_alt_amsl_m: float = PX4_SIH_HOME[2]
    physics_rate_hz: float = 1000.0
    tick_s: float = 0.005              # autopilot / telemetry tick: 200 Hz (PX4 SIH: 250 Hz)
    boot_ready_s: float = 3.0          # PX4 SITL reaches STANDBY ~3 s after its first heartbeat
    seed: int = 0
    wind: dict | None = None           # ``sim_bridge.dynamics.wind_from_config`` mapping
    inner_loop: str = "px4"            # PX4-faithful; "aiftsmc" (paper), "px4_pid" (rough)
    inner_loop_gains: dict | None = None   # further InnerLoopConfig fields (attitude gains,
                                           # command filter); None: InnerLoopConfig's defaults
    estimator: str = "ideal"           # telemetry estimate: "ekf" errors, "ideal" truth; auto:
                                       # ekf for the px4 inner loop (sim_bridge.autopilot.estimator)
    params: dict = field(default_factory=dict)   # PX4 parameter overrides for every vehicle
    vehicle_params: QuadrotorParams | None = None   # None: the F450 defaults
    # MAVLink 2 signing (sim_bridge.autopilot.signing_gate): a SigningKey keys every vehicle
    # from the start (never in the JSON form: ``python -m sim_bridge --signing-key-file``);
    # ``signing_accept_setup`` lets an unkeyed vehicle take its key from a SETUP_SIGNING (PX4
    # takes it only over USB: the bench, never a radio).
    signing_key: Any = None
    signing_accept_setup: bool = False
    # fault injection: a UDP port on 127.0.0.1 that takes {"reboot": i, "silent_s": s}
    # (SimBridge.reboot_vehicle); 0: any free port; None: no control port
    control_port: int | None = None
    # --- a Monte Carlo flight's plant (`companion campaign --sitl`): conditions the autopilot
    # does not know about.  Defaults leave the plant as above.
    mass_factor: float = 1.0           # physics mass = vehicle_params.mass_kg x this; the
                                       # autopilot (hover thrust, land detector) keeps the nominal
    estimator_scale: float = 1.0       # x every error std of the ekf estimate (0: none)
    estimator_seed: int | None = None  # seed of the estimate errors; None: ``seed``
    motor_efficiency: tuple[tuple[float, ...], ...] | None = None  # (n_vehicles, 4) in (0, 1]
    wind_table_file: str | None = None     # .npy (n, 6): force [N] and torque [N m] per row,
                                           # row j at plant time j * wind_table_dt_s; replaces
                                           # ``wind``
    wind_table_dt_s: float = 0.01
    setpoint_delay_ticks: int = 0      # offboard setpoints reach the plant this many ticks
                                       # (tick_s) late (a transport latency)

    def __post_init__(self) -> None:
        def bad(key: str, problem: str) -> ConfigError:
            return ConfigError(key, problem)
        self._check_campaign_fields(bad)
        if self.estimator not in ("auto", "ekf", "ideal"):
            raise bad("estimator", f"must be auto, ekf or ideal (got {self.estimator!r})")
        if self.n_vehicles < 1:
            raise bad("n_vehicles", f"must be >= 1 (got {self.n_vehicles})")
        if not self.speed > 0:
            raise bad("speed", f"must be > 0 (got {self.speed})")
        if not (math.isfinite(self.tick_s) and self.tick_s > 0):
            raise bad("tick_s", f"must be > 0 (got {self.tick_s})")
        steps = self.tick_s * self.physics_rate_hz
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            raise bad("tick_s", f"must be a whole number of physics steps (got {steps:g})")
        if self.lockstep:
            ticks = self.lockstep_period_s / self.tick_s
            if abs(ticks - round(ticks)) > 1e-6 or round(ticks) < 1:
                raise bad("lockstep_period_s", f"must be a whole number of ticks (got {ticks:g})")
        if self.start_pos_enu_m is not None and len(self.start_pos_enu_m) != self.n_vehicles:
            raise bad("start_pos_enu_m", f"needs {self.n_vehicles} entries")
        if self.local_origin_enu_m is not None and len(self.local_origin_enu_m) != self.n_vehicles:
            raise bad("local_origin_enu_m", f"needs {self.n_vehicles} entries")
        if self.start_yaw_rad is not None and len(self.start_yaw_rad) != self.n_vehicles:
            raise bad("start_yaw_rad", f"needs {self.n_vehicles} entries")
        if self.sysids is None:
            if self.sysid_base < 1 or self.sysid_base + self.n_vehicles - 1 > 254:
                raise bad("sysid_base", "sysids must stay within 1..254")
        else:
            if len(self.sysids) != self.n_vehicles:
                raise bad("sysids", f"needs {self.n_vehicles} entries (got {len(self.sysids)})")
            if any(isinstance(s, bool) or not isinstance(s, int) or not 1 <= s <= 254
                   for s in self.sysids):
                raise bad("sysids", f"must be integers in 1..254 (got {list(self.sysids)})")
            if len(set(self.sysids)) != len(self.sysids):
                raise bad("sysids", f"must be distinct (got {list(self.sysids)})")

    def _check_campaign_fields(self, bad) -> None:
        if not (isinstance(self.mass_factor, (int, float)) and math.isfinite(self.mass_factor)
                and self.mass_factor > 0):
            raise bad("mass_factor", f"must be a number > 0 (got {self.mass_factor!r})")
        if not (isinstance(self.estimator_scale, (int, float))
                and math.isfinite(self.estimator_scale) and self.estimator_scale >= 0):
            raise bad("estimator_scale", f"must be a number >= 0 (got {self.estimator_scale!r})")
        if self.estimator_seed is not None and (isinstance(self.estimator_seed, bool)
                                                or not isinstance(self.estimator_seed, int)):
            raise bad("estimator_seed", f"must be an integer or null (got {self.estimator_seed!r})")
        if self.motor_efficiency is not None:
            eff = self.motor_efficiency
            if len(eff) != self.n_vehicles or any(len(row) != 4 for row in eff):
                raise bad("motor_efficiency", f"needs {self.n_vehicles} rows of 4 motors")
            for i, row in enumerate(eff):
                for j, e in enumerate(row):
                    if isinstance(e, bool) or not isinstance(e, (int, float)) \
                            or not 0.0 < e <= 1.0:
                        raise bad(f"motor_efficiency[{i}][{j}]", f"must be in (0, 1] (got {e!r})")
        if not (isinstance(self.wind_table_dt_s, (int, float))
                and math.isfinite(self.wind_table_dt_s) and self.wind_table_dt_s > 0):
            raise bad("wind_table_dt_s", f"must be > 0 (got {self.wind_table_dt_s!r})")
        if self.wind_table_file is not None:
            if self.wind:
                raise bad("wind_table_file", "set either wind or wind_table_file, not both")
            wind_table_of(self.wind_table_file)          # readable, shape (n, 6), finite
        if isinstance(self.setpoint_delay_ticks, bool) or \
                not isinstance(self.setpoint_delay_ticks, int) or self.setpoint_delay_ticks < 0:
            raise bad("setpoint_delay_ticks",
                      f"must be an integer >= 0 (got {self.setpoint_delay_ticks!r})")

    def sysid(self, i: int) -> int:
        """MAVLink system id of vehicle ``i``."""
        return self.sysids[i] if self.sysids is not None else self.sysid_base + i

    def start_positions(self) -> list[tuple[float, float, float]]:
        """Return each vehicle's start position [m, world ENU] (default: a line along North)."""
        if self.start_pos_enu_m is not None:
            return [(float(p[0]), float(p[1]), float(p[2])) for p in self.start_pos_enu_m]
        return [(0.0, i * self.start_spacing_m, 0.0) for i in range(self.n_vehicles)]

    def local_origins(self) -> list[tuple[float, float, float]]:
        """PX4 local-NED origin of each vehicle [m; world ENU] (PX4: its own start point)."""
        if self.local_origin_enu_m is not None:
            return [(float(p[0]), float(p[1]), float(p[2])) for p in self.local_origin_enu_m]
        return self.start_positions()

    def estimator_kind(self) -> str:
        """"ekf" or "ideal" (auto: ekf for the px4 inner loop)."""
        if self.estimator == "auto":
            return "ekf" if self.inner_loop == "px4" else "ideal"
        return self.estimator

    def start_yaws(self) -> list[float]:
        """Return each vehicle's start yaw [rad, ENU: 0 = East] (default: facing North)."""
        if self.start_yaw_rad is not None:
            return [float(v) for v in self.start_yaw_rad]
        return [math.pi / 2] * self.n_vehicles     # facing North, like PX4 at boot

    def offboard_port(self, i: int) -> int:
        """Port a client binds for vehicle i (``udpin:0.0.0.0:<port>``)."""
        return self.remote_base_port + i

    # --- the JSON file form ---------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Return every field but ``signing_key`` as JSON values.

        Tuples become lists and ``vehicle_params`` its fields; :meth:`from_dict` restores an
        equal configuration (floats round-trip exactly).  The key stays out of files
        (``python -m sim_bridge --signing-key-file``).
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            if f.name in _NOT_IN_FILES:
                continue
            val = getattr(self, f.name)
            if f.name == "vehicle_params" and val is not None:
                val = {k.name: _jsonable(getattr(val, k.name)) for k in dataclasses.fields(val)}
            out[f.name] = _jsonable(val)
        return out

    @classmethod
    def from_dict(cls, data: Any, source: str = "config") -> BridgeConfig:
        """Build the configuration of a :meth:`to_dict` mapping (absent keys keep defaults).

        Raises :class:`ConfigError` naming ``source`` and the key for an unknown key or a bad
        value.
        """
        if not isinstance(data, dict):
            raise ConfigError(source, f"must be a JSON object (got {type(data).__name__})")
        fields = {f.name for f in dataclasses.fields(cls)}
        kw: dict[str, Any] = {}
        for key, val in data.items():
            if key in _NOT_IN_FILES:
                raise ConfigError(f"{source}.{key}", "a key is never part of a configuration "
                                                     "file: pass --signing-key-file PATH")
            if key not in fields:
                raise ConfigError(f"{source}.{key}",
                                  f"unknown key (known: {sorted(fields - _NOT_IN_FILES)})")
            if key == "vehicle_params" and val is not None:
                val = _vehicle_params(val, f"{source}.{key}")
            elif key == "inner_loop_gains" and isinstance(val, dict):
                val = {k: _tuples(v) for k, v in val.items()}
            elif isinstance(val, list):
                val = _tuples(val)
            kw[key] = val
        try:
            return cls(**kw)
        except ConfigError as exc:
            raise ConfigError(f"{source}.{exc.path}", exc.problem) from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(source, str(exc)) from None

    def write_json(self, path: str | Path) -> None:
        """Write :meth:`to_dict` to ``path`` (``python -m sim_bridge --config`` reads it)."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")


#: fields that never go into (or come from) a configuration file
_NOT_IN_FILES = frozenset({"signing_key"})


def wind_table_of(path: str | Path):
    """Read a ``wind_table_file``: a float (n, 6) array, n >= 2, every value finite.

    Raises :class:`ConfigError` naming ``wind_table_file`` and the problem.
    """
    import numpy as np

    key = "wind_table_file"
    try:
        table = np.load(str(path), allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise ConfigError(key, f"cannot read {path} as a .npy array: {exc}") from None
    if table.ndim != 2 or table.shape[1] != 6 or table.shape[0] < 2:
        raise ConfigError(key, f"{path}: needs shape (n >= 2, 6): force xyz [N], torque xyz "
                               f"[N m] per row (got {table.shape})")
    if not np.issubdtype(table.dtype, np.floating) or not np.isfinite(table).all():
        raise ConfigError(key, f"{path}: every value must be a finite float")
    return table.astype(np.float64)


def load_config_file(path: str | Path) -> BridgeConfig:
    """Read a :class:`BridgeConfig` from a JSON file (:meth:`BridgeConfig.write_json`)."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except OSError as exc:
        raise ConfigError(str(p), f"cannot read: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ConfigError(str(p), f"not JSON: {exc}") from None
    return BridgeConfig.from_dict(data, str(p))


def _jsonable(val: Any) -> Any:
    if isinstance(val, tuple):
        return [_jsonable(v) for v in val]
    if isinstance(val, dict):
        return {k: _jsonable(v) for k, v in val.items()}
    return val


def _tuples(val: Any) -> Any:
    return tuple(_tuples(v) for v in val) if isinstance(val, list) else val


def _vehicle_params(val: Any, path: str) -> QuadrotorParams:
    if not isinstance(val, dict):
        raise ConfigError(path, f"must be an object of QuadrotorParams fields (got {val!r})")
    names = {f.name for f in dataclasses.fields(QuadrotorParams)}
    for key in val:
        if key not in names:
            raise ConfigError(f"{path}.{key}", f"unknown key (known: {sorted(names)})")
    try:
        return QuadrotorParams(**{k: _tuples(v) for k, v in val.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(path, str(exc)) from None


def boot_yaws_enu_rad(boot_heading: str | float, mission_yaws_deg) -> tuple[float, ...]:
    """Boot yaw of each vehicle [rad; ENU, from East CCW] for a ``--boot-heading`` value.

    ``"north"``: every vehicle faces North (PX4 SIH boots that way, whatever the mission
    says); ``"mission"``: the given start yaws (``vehicles[].start_yaw_deg`` of a mission;
    ENU, 0 = East); a number or numeric string: a compass heading in degrees (0 = North,
    90 = East, clockwise), the way a vehicle is put down on a field.
    """
    n = len(mission_yaws_deg)
    spec = str(boot_heading).strip().lower()
    if spec == "north":
        return (math.pi / 2,) * n
    if spec == "mission":
        return tuple(math.radians(float(v)) for v in mission_yaws_deg)
    try:
        compass = float(spec)
    except ValueError:
        raise ValueError(f"boot heading: expected north, mission or a compass heading in "
                         f"degrees, got {boot_heading!r}") from None
    if not math.isfinite(compass):
        raise ValueError(f"boot heading: must be finite, got {boot_heading!r}")
    return (math.radians(90.0 - compass),) * n


def free_udp_port_block(n: int, start: int | None = None, stop: int = 60000,
                        host: str = "127.0.0.1") -> int:
    """Return a port p such that UDP ports p .. p+n-1 can all be bound right now.

    Meant for tests running in parallel with each other: without ``start`` the search begins
    at a random point in [20000, 50000) so that parallel runs rarely probe the same block;
    there is an unavoidable race between this check and the later bind.
    """
    if start is None:
        start = random.randrange(20000, 50000)
    p = start
    while p + n <= stop:
        socks = []
        try:
            for k in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind((host, p + k))
                # Also check the wildcard address, which the bridge binds.
            for s in socks:
                s.close()
            socks = []
            probe = []
            try:
                for k in range(n):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    probe.append(s)
                    s.bind(("0.0.0.0", p + k))
                return p
            except OSError:
                pass
            finally:
                for s in probe:
                    s.close()
        except OSError:
            pass
        finally:
            for s in socks:
                s.close()
        p += n
    raise OSError(f"no block of {n} free UDP ports in [{start}, {stop})")
