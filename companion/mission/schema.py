"""Mission schema, version 1: frozen dataclasses built by :mod:`companion.mission.load`.

Every physical field carries its unit (and frame, where it has one) in its name, exactly as
the YAML key does; ``docs/mission-schema.md`` documents each key with unit, range and
default.  All containers are tuples, all dataclasses are frozen with slots, so a loaded
mission cannot be changed by the code that flies it.  Mappings from the YAML (formation
offsets, graph weights) are stored as tuples of records, with lookup methods.

Frames: mission ENU (x East, y North, z Up) with its origin at ``field.geodetic_origin``;
angles in degrees in the file (``*_deg``), yaw from East counter-clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from companion.obstacle import Obstacle
from flightcore.frames import GeodeticOrigin

SCHEMA_VERSION = 1

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

# Allowed values of the enum-like keys (the loader checks against these).
ROLES = ("leader", "follower")
SIG_MODES = ("smooth", "literal")
SIGN_MODES = ("tanh", "literal")
ADAPTIVE_MODES = ("bounded", "paper")
INNER_LOOPS = ("aiftsmc", "px4", "px4_pid")
LAWS = ("aiftsmc", "linear_smc", "pid", "px4_position")   # control.law, docs/campaign.md
WIND_MODELS = ("paper", "none", "constant", "gusts", "dryden_like")
LINK_LOSS_ACTIONS = ("hold", "land")
SPRAY_COMMANDS = ("do_set_actuator", "do_set_servo")


@dataclass(frozen=True, slots=True)
class FieldSource:
    """Where an imported field came from (``field.boundary``: a GeoJSON, KML or QGC file)."""

    file: str                          # as written in the mission (relative to it)
    format: str                        # "geojson" | "kml" | "qgc_plan"
    feature: str                       # "feature 0 ('north plot')"
    boundary_lat_lon_deg: tuple[Vec2, ...]
    holes_lat_lon_deg: tuple[tuple[Vec2, ...], ...]
    conversion_error_m: float          # horizontal bound: planar vs WGS-84 geodesics [m]
    ground_drop_m: float               # largest drop of the ground below the ENU plane [m]
    flight_frame_difference_m: float   # pymap3d ENU vs companion.frames (flight path) [m]


@dataclass(frozen=True, slots=True)
class Field:
    """The crop field: a simple polygon in mission ENU [m] plus spraying geometry.

    Holes are no-fly, no-spray zones.
    """

    boundary_enu_m: tuple[Vec2, ...]   # (K, 2) vertices, implicitly closed, either orientation
    working_height_m: float            # flight/spray height above ground [m; ENU z]
    swath_width_m: float               # spray swath of one vehicle [m]
    lane_overlap_m: float              # overlap between neighbouring swaths [m]
    geodetic_origin: GeodeticOrigin
    holes_enu_m: tuple[tuple[Vec2, ...], ...] = ()   # inside the boundary, apart [m; ENU]
    hole_clearance_m: float = 0.3      # planned tracks keep this far out of every hole [m]
    source: FieldSource | None = None  # set when the boundary came from a file

    @property
    def signed_area_m2(self) -> float:
        """Shoelace area [m^2]; > 0 when the boundary is counter-clockwise."""
        pts = self.boundary_enu_m
        acc = 0.0
        for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1]):
            acc += x0 * y1 - x1 * y0
        return 0.5 * acc

    @property
    def area_m2(self) -> float:
        """Area enclosed by the boundary [m^2] (holes included)."""
        return abs(self.signed_area_m2)

    @property
    def holes_area_m2(self) -> float:
        """Area of the holes [m^2]."""
        out = 0.0
        for h in self.holes_enu_m:
            acc = 0.0
            for (x0, y0), (x1, y1) in zip(h, h[1:] + h[:1]):
                acc += x0 * y1 - x1 * y0
            out += abs(0.5 * acc)
        return out

    @property
    def sprayable_area_m2(self) -> float:
        """Field minus holes [m^2] (obstacle footprints not subtracted)."""
        return self.area_m2 - self.holes_area_m2


@dataclass(frozen=True, slots=True)
class VehicleModel:
    """Rigid-body and rotor parameters of the airframe.

    Same field names as ``sim_bridge.dynamics.params.QuadrotorParams``; see
    ``Mission.vehicle_params()``.
    """

    mass_kg: float
    inertia_kg_m2: Vec3                # diag(Jx, Jy, Jz) [kg m^2; body FLU]
    arm_length_m: float
    gravity_m_s2: float
    drag_trans_n_s_m: Vec3             # translational drag [N s/m]
    drag_rot_n_m_s2: Vec3              # rotational drag on rate*|rate| [N m s^2]
    rotor_inertia_kg_m2: float
    thrust_coeff_n_s2: float           # T = k_f * Omega^2 [N s^2]
    yaw_moment_coeff_m: float          # yaw torque per N of rotor thrust [m]
    max_thrust_per_motor_n: float
    motor_time_constant_s: float

    def as_dict(self) -> dict[str, Any]:
        """Field name -> value (tuples kept), e.g. for ``QuadrotorParams(**d)``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True, slots=True)
class MavlinkEndpoint:
    """How to reach one vehicle's autopilot."""

    url: str | None                    # pymavlink connection string; None: from CLI / --sitl
    system_id: int                     # 1..255, unique in the mission
    component_id: int                  # 1..255 (autopilot component, normally 1)


@dataclass(frozen=True, slots=True)
class VehicleSpec:
    """One vehicle of the fleet."""

    id: str
    role: str                          # "leader" | "follower"
    start_enu_m: Vec3                  # take-off position [m; mission ENU]
    start_yaw_deg: float               # initial yaw [deg; ENU, from East CCW]
    mavlink: MavlinkEndpoint
    origin_enu_m: Vec3                 # where its PX4 local-NED origin is [m; mission ENU]
    origin_from_start: bool            # True when origin_enu_m was defaulted to start_enu_m

    @property
    def is_leader(self) -> bool:
        """Whether this vehicle is the formation leader."""
        return self.role == "leader"


@dataclass(frozen=True, slots=True)
class FormationOffset:
    """Desired position of a vehicle relative to the leader [m; mission ENU]."""

    vehicle_id: str
    offset_enu_m: Vec3


@dataclass(frozen=True, slots=True)
class GraphEdge:
    """``receive_from`` entry: ``follower_id`` uses ``source_id``'s state with ``weight``.

    A source equal to the leader gives the paper's leader access b_i = weight; a follower
    source gives the adjacency a_ij = weight (paper eq. 35).
    """

    follower_id: str
    source_id: str
    weight: float


@dataclass(frozen=True, slots=True)
class Formation:
    """The formation: every vehicle's offset from the leader and the communication graph."""

    offsets: tuple[FormationOffset, ...]   # one per vehicle, in vehicles order
    edges: tuple[GraphEdge, ...]

    def offset_enu_m(self, vehicle_id: str) -> Vec3:
        """Return the offset of ``vehicle_id`` from the leader [m; ENU]; KeyError if unknown."""
        for o in self.offsets:
            if o.vehicle_id == vehicle_id:
                return o.offset_enu_m
        raise KeyError(vehicle_id)

    def sources_of(self, follower_id: str) -> tuple[GraphEdge, ...]:
        """Edges into ``follower_id`` (its graph neighbours, incl. the leader if b_i > 0)."""
        return tuple(e for e in self.edges if e.follower_id == follower_id)

    def receive_map(self) -> dict[str, dict[str, float]]:
        """Return a fresh ``{follower_id: {source_id: weight}}`` dict.

        It is the input of ``companion.formation.graph.FormationGraph.from_receive_map``.
        """
        out: dict[str, dict[str, float]] = {}
        for e in self.edges:
            out.setdefault(e.follower_id, {})[e.source_id] = e.weight
        return out

    def offsets_dict(self) -> dict[str, Vec3]:
        """Return a fresh ``{vehicle_id: offset_enu_m}`` dict."""
        return {o.vehicle_id: o.offset_enu_m for o in self.offsets}


@dataclass(frozen=True, slots=True)
class GuidanceConfig:
    """APF shaping and coverage-path parameters (owned by ``companion.guidance``).

    ``apf_kwargs()`` / ``coverage_kwargs()`` map them onto ``guidance.apf.ApfParams`` and
    ``guidance.coverage.plan_coverage``.
    """

    k_attraction: float = 3.0          # k_a, Table I
    k_repulsion: float = 0.5           # k_r, Table I
    cruise_speed_m_s: float = 1.0      # leader speed along the lanes
    vertical_speed_m_s: float = 0.5    # climb / descent speed
    max_accel_m_s2: float = 1.0        # reference-path acceleration limit
    max_jerk_m_s3: float = 2.0         # reference-path jerk limit
    vortex_gain: float = 1.0           # tangential APF term vs local minima (0 = off)
    max_repulsive_accel_m_s2: float = 8.0   # cap on |F_r| per obstacle [m/s^2]
    deflection_damping_ratio: float = 1.0   # of the APF shaper's deflection dynamics
    max_deflection_accel_m_s2: float = 1.5   # bound on |Delta''|
    max_deflection_speed_m_s: float = 1.0   # bound on |Delta'|
    vortex_lookahead_s: float = 1.0    # vortex gated by nominal + lookahead * nominal velocity
    planning_margin_m: float = 0.3     # obstacles inflated by this in the shaper
    prediction_s: float = 0.4          # shaper evaluates the field at r + prediction_s * r'
    lane_heading_deg: float | None = None   # lane direction [deg; ENU]; None = longest edge
    edge_overlap_m: float = 0.1        # outer passes overhang the boundary by this
    end_overshoot_m: float = 0.3       # lanes extend this far past the field at both ends
    join_height_m: float = 1.0         # followers hold their start offset until the leader's
                                       # nominal altitude reaches this [m], then join the slot
    join_duration_s: float = 4.0       # minimum-jerk join from the start offset to the slot [s]
    separation_activation_m: float = 0.9   # vehicle-vehicle repulsion acts below this distance [m]
    separation_gain_per_m: float = 5.0 # slot shift k (d_act - d)^2 [1/m]; 0 = off
    separation_max_m: float = 0.4      # bound on the repulsive slot shift [m]

    def apf_kwargs(self) -> dict[str, float]:
        """Keyword arguments of ``companion.guidance.apf.ApfParams``."""
        return {
            "k_a": self.k_attraction, "k_r": self.k_repulsion,
            "max_repulsive_force": self.max_repulsive_accel_m_s2,
            "k_vortex": self.vortex_gain, "damping_ratio": self.deflection_damping_ratio,
            "max_deflection_accel_m_s2": self.max_deflection_accel_m_s2,
            "max_deflection_speed_m_s": self.max_deflection_speed_m_s,
            "lookahead_s": self.vortex_lookahead_s,
            "planning_margin_m": self.planning_margin_m, "prediction_s": self.prediction_s,
        }

    def coverage_kwargs(self) -> dict[str, Any]:
        """Return the keyword arguments of ``companion.guidance.coverage.plan_coverage``.

        ``lane_direction`` is in radians or ``"longest_edge"``.
        """
        heading = ("longest_edge" if self.lane_heading_deg is None
                   else math.radians(self.lane_heading_deg))
        return {"lane_direction": heading, "edge_overlap_m": self.edge_overlap_m,
                "end_overshoot_m": self.end_overshoot_m}


@dataclass(frozen=True, slots=True)
class SlidingModeGains:
    """AIFTSMC gains for one loop, per axis (x, y, z) or (phi, theta, psi)."""

    c1: Vec3
    c2: Vec3
    c3: Vec3
    alpha: Vec3
    rho1: Vec3
    rho2: Vec3
    lambda_: Vec3                      # YAML key ``lambda``; text requires 0 < lambda < 1
    k1_init: Vec3
    k2_init: Vec3
    sig_mode: str                      # "smooth" | "literal" (|e|^alpha sgn e)
    sig_eps: float
    sign_mode: str                     # "tanh" | "literal" (sign s)
    sign_eps: float
    adaptive: str                      # "bounded" (leak + projection) | "paper" (eq. 17/29)
    leak_per_s: float
    k1_max: float                      # projection ceiling of k1_hat (bounded only)
    k2_max: float                      # projection ceiling of k2_hat (bounded only)
    adapt_dead_zone_m_s: float = 0.0   # position law only: |s| below this does not adapt
                                       # the gains (0 = eq. 17 as printed)


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlConfig:
    """The ``control`` section: control rate, AIFTSMC gains, tilt limit and yaw schedule."""

    rate_hz: float = 100.0             # companion control rate
    position: SlidingModeGains
    attitude: SlidingModeGains
    max_tilt_deg: float = 25.0         # tilt saturation of the desired attitude (eq. 4)
    yaw_deg: float | None = None       # desired yaw [deg; ENU, from East CCW]; None ("boot"):
                                       # each vehicle holds the heading read before take-off
    yaw_slew_rate_deg_s: float = 45.0  # mean rate of the turn from the boot heading to yaw_deg
    max_heading_error_deg: float = 10.0   # followers join their slots only when every vehicle's
                                       # |yaw - yaw setpoint| is below this [deg]
    max_thrust_fraction: float = 0.9   # collective thrust limit as a fraction of 4*T_max
    min_thrust_fraction: float = 0.1   # collective thrust floor as a fraction of 4*T_max
    velocity_blend_omega_rad_s: float = 0.0   # crossover of the velocity/position consistency
                                       # filter on the autopilot's estimate (0 = off)
    law: str = "aiftsmc"               # position law, companion.formation.baselines.LAWS


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    """The ``autopilot`` section: the simulated PX4's inner loop, physics rate and estimator."""

    inner_loop: str = "px4"            # "aiftsmc" | "px4" | "px4_pid"
    physics_rate_hz: float = 1000.0
    hover_thrust: float | None = None  # MPC_THR_HOVER in (0, 1); None: read it / derive it
    command_filter_omega_rad_s: float = 25.0   # critically damped filter -> desired-angle
                                               # derivatives
    estimator: str = "ideal"           # "ideal" (default until the controller flies through
                                       # EKF drift) | "ekf" | "auto" (ekf for px4)

    def estimator_kind(self) -> str:
        """Return the simulated autopilot's estimate: "ekf" or "ideal".

        "ekf" gives PX4-EKF-like errors (sim_bridge.autopilot.estimator), "ideal" the truth.
        """
        if self.estimator == "auto":
            return "ekf" if self.inner_loop == "px4" else "ideal"
        return self.estimator


@dataclass(frozen=True, slots=True)
class WindConfig:
    """Disturbance model of the ``wind`` section.

    Key names are the keyword arguments of the builders in ``sim_bridge.dynamics.wind``
    (``paper_wind``, ``constant_wind``, ``gust_wind``, ``dryden_like_wind``); only the keys of the
    selected model may appear in the file, the others keep the builders' defaults here.
    ``as_config()`` feeds ``wind_from_config``.
    """

    model: str                         # see WIND_MODELS
    force_scale: Vec3 = (1.0, 1.0, 1.0)   # paper: per-axis factors on the paper's force
    torque_scale: Vec3 = (1.0, 1.0, 1.0)   # paper: per-axis factors on the paper's torque
    force_enu_n: Vec3 = (0.0, 0.0, 0.0)   # constant: force [N; ENU]
    torque_body_n_m: Vec3 = (0.0, 0.0, 0.0)   # constant: torque [N m; body FLU]
    mean_force_enu_n: Vec3 = (0.0, 0.0, 0.0)   # gusts, dryden_like: mean force [N; ENU]
    force_amplitude_n: Vec3 = (1.0, 1.0, 0.3)   # gusts: max |1-cos peak| per axis [N; ENU]
    torque_amplitude_n_m: Vec3 = (0.02, 0.02, 0.02)   # gusts: max |peak| per axis
                                                      # [N m; body FLU]
    mean_interval_s: float = 8.0       # gusts: mean (exponential) gap between gusts
    duration_s: Vec2 = (1.0, 4.0)      # gusts: [min, max] gust duration
    sigma_force_n: Vec3 = (0.5, 0.5, 0.2)   # dryden_like: std-dev of the force [N; ENU]
    sigma_torque_n_m: Vec3 = (0.02, 0.02, 0.02)   # dryden_like: std-dev of the torque
                                                  # [N m; body FLU]
    correlation_time_s: float = 2.0    # dryden_like: first-order correlation time
    horizon_s: float = 1200.0          # gusts, dryden_like: length of the precomputed table
    table_dt_s: float = 0.01           # gusts, dryden_like: table step
    seed: int = 0                      # gusts, dryden_like

    def as_config(self) -> dict[str, Any]:
        """Return ``{"model": ..., <the selected model's keys>}`` for ``wind_from_config``.

        Vectors are lists.
        """
        out: dict[str, Any] = {"model": self.model}
        for key in WIND_MODEL_KEYS[self.model]:
            val = getattr(self, key)
            out[key] = list(val) if isinstance(val, tuple) else val
        return out


# Keys each wind model accepts besides ``model`` (= the builder's keyword arguments).
WIND_MODEL_KEYS: dict[str, tuple[str, ...]] = {
    "none": (),
    "paper": ("force_scale", "torque_scale"),
    "constant": ("force_enu_n", "torque_body_n_m"),
    "gusts": ("seed", "mean_force_enu_n", "force_amplitude_n", "torque_amplitude_n_m",
              "mean_interval_s", "duration_s", "horizon_s", "table_dt_s"),
    "dryden_like": ("seed", "mean_force_enu_n", "sigma_force_n", "sigma_torque_n_m",
                    "correlation_time_s", "horizon_s", "table_dt_s"),
}


@dataclass(frozen=True, slots=True)
class TimingConfig:
    """The ``timing`` section: hover after take-off, metrics transient, landing timeout [s]."""

    hover_after_takeoff_s: float = 3.0 # hold at working height before coverage
    transient_s: float = 10.0          # metrics ignore the first transient_s of flight
    land_timeout_s: float = 60.0       # give up waiting for touchdown/disarm after this


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """The ``safety`` section: separation, clearance, tilt and altitude limits, link loss."""

    min_separation_m: float = 0.7
    min_obstacle_clearance_m: float = 0.3
    max_tilt_deg: float = 35.0         # land if exceeded
    geofence_margin_m: float = 3.0     # geofence = field polygon grown by this margin
    max_altitude_m: float = 6.0
    link_loss_action: str = "hold"     # "hold" | "land"
    link_timeout_s: float = 1.0


@dataclass(frozen=True, slots=True)
class SimConfig:
    """The ``sim`` section: the flight's duration limit [s] and the random seed."""

    duration_limit_s: float = 900.0
    seed: int = 0


@dataclass(frozen=True, slots=True)
class TransportConfig:
    """The ``transport`` section: setpoint and heartbeat rates, command retries, signing."""

    setpoint_rate_hz: float = 100.0
    heartbeat_rate_hz: float = 1.0     # the companion's HEARTBEAT on each link
    command_ack_timeout_s: float = 1.0
    command_retries: int = 3
    configure_streams: bool = True      # SET_MESSAGE_INTERVAL telemetry set-up before streaming
    # MAVLink 2 signing key file, resolved against the mission file's directory (checked when
    # the mission loads; the key itself is read again only by ``companion fly``)
    signing_key_file: str | None = None


@dataclass(frozen=True, slots=True)
class SprayConfig:
    """The spray boom of every vehicle and when it is on (``spray`` section).

    On only while the leader's nominal point is on a lane, the vehicle is over the field and
    outside every hole, flies at least ``min_ground_speed_m_s`` and is off its lane track
    by less than ``detour_off_m`` (obstacle detours); switched with MAVLink as PX4 sprayers
    are: ``do_set_actuator`` (MAV_CMD_DO_SET_ACTUATOR 187: param ``actuator`` = the value, the
    output that has "Peripheral via Actuator Set <actuator>" as its function) or
    ``do_set_servo`` (MAV_CMD_DO_SET_SERVO 183: servo ``servo_instance``, PWM).
    """

    command: str = "do_set_actuator"   # see SPRAY_COMMANDS
    actuator: int = 1                  # do_set_actuator: 1..6 (param1..param6)
    actuator_set: int = 0              # do_set_actuator: param7, index of the set of six
    on_value: float = 1.0              # do_set_actuator: [-1, 1]
    off_value: float = -1.0
    servo_instance: int = 9            # do_set_servo: param1
    on_pwm_us: float = 1900.0          # do_set_servo: param2 [us]
    off_pwm_us: float = 1100.0
    min_ground_speed_m_s: float = 0.3   # below this the boom is off [m/s]
    detour_off_m: float = 0.5          # off while farther than this from the lane track [m]


# Keys each spray command accepts besides the gating keys.
SPRAY_COMMAND_KEYS: dict[str, tuple[str, ...]] = {
    "do_set_actuator": ("actuator", "actuator_set", "on_value", "off_value"),
    "do_set_servo": ("servo_instance", "on_pwm_us", "off_pwm_us"),
}


@dataclass(frozen=True, slots=True)
class Mission:
    """A validated mission (``load_mission`` is the only intended constructor)."""

    schema_version: int
    name: str
    description: str
    field: Field
    vehicle_model: VehicleModel
    vehicles: tuple[VehicleSpec, ...]
    formation: Formation
    obstacles: tuple[Obstacle, ...]
    guidance: GuidanceConfig
    control: ControlConfig
    autopilot: AutopilotConfig
    wind: WindConfig
    timing: TimingConfig
    safety: SafetyConfig
    sim: SimConfig
    transport: TransportConfig
    source: str | None = None          # file it was loaded from, if any
    spray: SprayConfig | None = None   # None: no spray section, "spraying" = coverage phase

    @property
    def leader(self) -> VehicleSpec:
        """The leader's vehicle entry."""
        return next(v for v in self.vehicles if v.is_leader)

    @property
    def vehicle_ids(self) -> tuple[str, ...]:
        """The vehicle ids in mission order."""
        return tuple(v.id for v in self.vehicles)

    def vehicle(self, vehicle_id: str) -> VehicleSpec:
        """Return the vehicle entry of ``vehicle_id``; KeyError if unknown."""
        for v in self.vehicles:
            if v.id == vehicle_id:
                return v
        raise KeyError(vehicle_id)

    def position_smc_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``companion.formation.position.PositionSmcParams``.

        That law uses one value per gain for x, y and z; per-axis values that differ raise
        :class:`MissionError` (the loader calls this, so a mission never gets that far).
        """
        from companion.errors import MissionError

        g, vm, c = self.control.position, self.vehicle_model, self.control
        out: dict[str, Any] = {}
        for key, name in (("c1", "c1"), ("c2", "c2"), ("c3", "c3"), ("alpha", "alpha"),
                          ("lambda", "lambda_"), ("rho1", "rho1"), ("rho2", "rho2"),
                          ("k1_init", "k1_init"), ("k2_init", "k2_init")):
            vals = getattr(g, name)
            if len(set(vals)) != 1:
                raise MissionError(f"control.position.{key}",
                                   "the position law uses one value for x, y and z; give a "
                                   f"single number (got {list(vals)})")
            out["lam" if key == "lambda" else key] = vals[0]
        t_all = 4.0 * vm.max_thrust_per_motor_n
        out.update(
            sig_mode=g.sig_mode, sig_eps_m=g.sig_eps, sign_mode=g.sign_mode,
            sign_eps_m_s=g.sign_eps, adaptive_mode=g.adaptive, leak_per_s=g.leak_per_s,
            k1_max=g.k1_max, k2_max=g.k2_max, adapt_dead_zone_m_s=g.adapt_dead_zone_m_s,
            mass_kg=vm.mass_kg,
            gravity_m_s2=vm.gravity_m_s2, drag_n_s_m=vm.drag_trans_n_s_m,
            max_tilt_rad=math.radians(c.max_tilt_deg),
            thrust_max_n=t_all * c.max_thrust_fraction,
            thrust_min_n=t_all * c.min_thrust_fraction)
        return out

    def inner_loop_kwargs(self) -> dict[str, Any]:
        """Return the keyword arguments of ``sim_bridge.autopilot.inner_loop.InnerLoopConfig``.

        They come from the attitude gains and the autopilot block.
        """
        g, a = self.control.attitude, self.autopilot
        return {
            "kind": a.inner_loop, "c1": g.c1, "c2": g.c2, "c3": g.c3, "alpha": g.alpha,
            "lam": g.lambda_, "rho1": g.rho1, "rho2": g.rho2, "k1_init": g.k1_init,
            "k2_init": g.k2_init, "smooth_sig": g.sig_mode == "smooth",
            "sig_eps_e_rad": g.sig_eps, "sig_eps_s": g.sign_eps,
            "bounded_gains": g.adaptive == "bounded", "gain_leak_per_s": g.leak_per_s,
            "k1_max": g.k1_max, "k2_max": g.k2_max,
            "cmd_filter_omega_rad_s": a.command_filter_omega_rad_s,
        }

    def vehicle_params(self):
        """Return the airframe as ``sim_bridge.dynamics.params.QuadrotorParams``."""
        # lazy import: the companion core does not need the plant to load a mission
        from flightcore.vehicle import QuadrotorParams

        return QuadrotorParams(**self.vehicle_model.as_dict())
