"""Telemetry streams of one emulated vehicle: rate scheduling per link and message builders.

Rates are PX4's ``onboard``-mode defaults as measured on SITL (see the table in
``docs/notes/sim_bridge.md``), all in simulated time.  SET_MESSAGE_INTERVAL changes one
link's rate, as on PX4 (streams are per MAVLink instance).  The emission grid is the bridge's
autopilot tick (default 5 ms = 200 Hz; PX4's SIH loop runs at 250 Hz), so no stream exceeds
200 Hz; PX4 itself reached 124 Hz / 210 Hz for 200 Hz / 1 kHz requests.

Builders read a ``Snapshot`` (lazy, per-tick cache of the frame conversions) and produce
pymavlink message objects; frame conversions all go through ``companion.frames``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from flightcore import frames
from flightcore.frames import GeodeticOrigin  # noqa: F401  (re-exported: bridge, vehicle)

HEARTBEAT_ID = mavlink.MAVLINK_MSG_ID_HEARTBEAT

# message id -> default rate [Hz] on the offboard ("onboard" mode) link, as observed on PX4 SITL.
ONBOARD_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: 50.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 10.0,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: 10.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}

# GCS link: PX4 "normal" mode rates (lower than onboard; keeps a watching QGC cheap).
GCS_RATES_HZ: dict[int, float] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 15.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    mavlink.MAVLINK_MSG_ID_ALTITUDE: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: 2.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}

# One-shot messages REQUEST_MESSAGE can produce besides the streams.
ONE_SHOT_IDS = frozenset({mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION})

# SYS_STATUS sensor bits as PX4 SITL reported them (before / after the preflight checks pass).
SENSORS_PRESENT_BOOT, SENSORS_ENABLED_BOOT, SENSORS_HEALTH_BOOT = 0x0300400F, 0x0301400F, 0x0320883F
SENSORS_PRESENT, SENSORS_ENABLED, SENSORS_HEALTH = 0x0300402F, 0x0301402F, 0x0320C83F
PREARM_CHECK = mavlink.MAV_SYS_STATUS_PREARM_CHECK

AUTOPILOT_CAPABILITIES = 0xE8FF       # as PX4 SITL reported
FLIGHT_SW_VERSION = 0x01110040
OS_SW_VERSION = 0x06122CFF
CUSTOM_VERSION = [0, 0, 0, 111, 59, 62, 231, 2]


class StreamSchedule:
    """Per-link stream rates and next-due times (simulated time)."""

    def __init__(self, default_rates_hz: dict[int, float]) -> None:
        self.defaults = dict(default_rates_hz)
        self.rates_hz = dict(default_rates_hz)
        self._next_due = {mid: 0.0 for mid in default_rates_hz}

    def known(self, msg_id: int) -> bool:
        """Tell whether ``msg_id`` is a stream this vehicle can send."""
        return msg_id in self.defaults

    def set_interval(self, msg_id: int, interval_us: float, t_s: float) -> None:
        """Interval semantics of MAV_CMD_SET_MESSAGE_INTERVAL: <0 off, 0 default, >0 period."""
        if interval_us < 0:
            self.rates_hz[msg_id] = 0.0
        elif interval_us == 0:
            self.rates_hz[msg_id] = self.defaults[msg_id]
        else:
            self.rates_hz[msg_id] = 1e6 / interval_us
        self._next_due[msg_id] = t_s

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 disabled, else the period; 0 for unknown ids."""
        if msg_id not in self.rates_hz:
            return 0
        hz = self.rates_hz[msg_id]
        # int32 on the wire: a period asked for as 3e38 us is reported as the longest one
        return -1 if hz <= 0 else int(min(round(1e6 / hz), 0x7FFFFFFF))

    def due(self, t_s: float) -> list[int]:
        """Ids whose next emission is due at ``t_s``; advances their schedule."""
        out = []
        eps = 1e-9
        for mid, hz in self.rates_hz.items():
            if hz <= 0.0:
                continue
            nd = self._next_due[mid]
            if t_s + eps >= nd:
                out.append(mid)
                period = 1.0 / hz
                nd += period
                if nd <= t_s:                  # fell behind (rate above the tick): no bursts
                    nd = t_s + period
                self._next_due[mid] = nd
        return out


class Snapshot:
    """The vehicle's state at one tick, with frame conversions computed at most once."""

    __slots__ = ("t_s", "stamp_s", "pos_enu", "vel_enu", "euler", "euler_rate", "acc_fn",
                 "start_enu", "origin", "_cache")

    def __init__(self, t_s, pos_enu, vel_enu, euler, euler_rate, acc_fn, start_enu, origin,
                 boot_offset_s: float = 0.0) -> None:
        self.t_s = t_s
        # time since the vehicle's (last) boot: what time_boot_ms / time_usec carry
        self.stamp_s = max(0.0, t_s - boot_offset_s)
        self.pos_enu = pos_enu
        self.vel_enu = vel_enu
        self.euler = euler
        self.euler_rate = euler_rate
        self.acc_fn = acc_fn            # () -> specific force [m/s^2; ENU]
        self.start_enu = start_enu
        self.origin = origin
        self._cache: dict[Any, Any] = {}

    def _get(self, key, fn):
        c = self._cache
        if key not in c:
            c[key] = fn()
        return c[key]

    @property
    def pos_ned_local(self) -> np.ndarray:
        """[m; NED] relative to the vehicle's own start point (PX4 local origin)."""
        return self._get("pn", lambda: frames.enu_to_ned(self.pos_enu - self.start_enu))

    @property
    def vel_ned(self) -> np.ndarray:
        """Velocity [m/s; NED]."""
        return self._get("vn", lambda: frames.enu_to_ned(self.vel_enu))

    @property
    def euler_ned(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw [rad] of body FRD in NED."""
        return self._get("en", lambda: frames.euler_enu_to_ned(*self.euler))

    @property
    def rates_frd(self) -> np.ndarray:
        """Body rates [rad/s; FRD]."""
        return self._get("wf", lambda: frames.flu_to_frd(
            frames.euler_rates_to_body_rates(self.euler, self.euler_rate)))

    @property
    def q_flu2enu(self) -> np.ndarray:
        """Attitude quaternion (w, x, y, z), body FLU -> world ENU."""
        return self._get("qe", lambda: frames.euler_zyx_to_quat(*self.euler))

    @property
    def q_frd2ned(self) -> np.ndarray:
        """Attitude quaternion (w, x, y, z), body FRD -> world NED (as PX4 sends it)."""
        return self._get("qn", lambda: frames.q_flu2enu_to_q_frd2ned(self.q_flu2enu))

    @property
    def geodetic(self) -> tuple[float, float, float]:
        """WGS-84 position (lat [deg], lon [deg], alt [m AMSL])."""
        o = self.origin
        return self._get("geo", lambda: frames.enu_to_geodetic(self.pos_enu, o.lat_deg, o.lon_deg,
                                                                o.alt_amsl_m))

    @property
    def specific_force_frd(self) -> np.ndarray:
        """Specific force [m/s^2; body FRD]: what an accelerometer measures (-g on z at rest)."""
        def f():
            r = frames.quat_to_rotmat(self.q_flu2enu)         # R_flu2enu
            return frames.flu_to_frd(r.T @ self.acc_fn())
        return self._get("sf", f)


def _ms(t_s: float) -> int:
    """time_boot_ms of a simulated time (robust to t = k * dt rounding just below k ms)."""
    return int(t_s * 1000.0 + 1e-6)


def _us(t_s: float) -> int:
    return int(t_s * 1e6 + 1e-3)


def _cdeg(yaw_rad: float) -> int:
    return int(round(math.degrees(yaw_rad) * 100.0)) % 36000


def _i32(v: float) -> int:
    return max(-2**31, min(2**31 - 1, int(round(v))))


class MessageFactory:
    """Builds the telemetry messages of one vehicle from its commander and a snapshot."""

    def __init__(self, vehicle) -> None:
        self.v = vehicle          # EmulatedVehicle (commander, params, home, uid)

    def build(self, msg_id: int, s: Snapshot):
        """Build message ``msg_id`` from snapshot ``s``; None if unknown or not available yet."""
        fn = self._builders.get(msg_id)
        return None if fn is None else fn(self, s)

    def heartbeat(self, s: Snapshot):
        """Build HEARTBEAT: PX4 autopilot, the commander's modes and system status."""
        c = self.v.commander
        return mavlink.MAVLink_heartbeat_message(
            type=int(self.v.params.get("MAV_TYPE")), autopilot=mavlink.MAV_AUTOPILOT_PX4,
            base_mode=c.base_mode(), custom_mode=c.custom_mode(),
            system_status=int(c.system_status(s.t_s)), mavlink_version=3)

    def sys_status(self, s: Snapshot):
        """Build SYS_STATUS: sensor bits (pre-arm check when arming would pass), battery."""
        c = self.v.commander
        if c.booted(s.t_s):
            present, enabled, health = SENSORS_PRESENT, SENSORS_ENABLED, SENSORS_HEALTH
            if not c.arming_denials(s.t_s):
                health |= PREARM_CHECK
        else:
            present, enabled = SENSORS_PRESENT_BOOT, SENSORS_ENABLED_BOOT
            health = SENSORS_HEALTH_BOOT
        return mavlink.MAVLink_sys_status_message(
            onboard_control_sensors_present=present, onboard_control_sensors_enabled=enabled,
            onboard_control_sensors_health=health, load=60, voltage_battery=16200,
            current_battery=-100, battery_remaining=100, drop_rate_comm=0, errors_comm=0,
            errors_count1=0, errors_count2=0, errors_count3=0, errors_count4=0,
            onboard_control_sensors_present_extended=0, onboard_control_sensors_enabled_extended=0,
            onboard_control_sensors_health_extended=1)

    def extended_sys_state(self, s: Snapshot):
        """Build EXTENDED_SYS_STATE: the commander's landed state."""
        return mavlink.MAVLink_extended_sys_state_message(
            vtol_state=0, landed_state=int(self.v.commander.landed_state()))

    def attitude(self, s: Snapshot):
        """Build ATTITUDE: Euler angles FRD in NED [rad] and body rates FRD [rad/s]."""
        r, p, y = s.euler_ned
        w = s.rates_frd
        return mavlink.MAVLink_attitude_message(
            time_boot_ms=_ms(s.stamp_s), roll=r, pitch=p, yaw=y,
            rollspeed=w[0], pitchspeed=w[1], yawspeed=w[2])

    def attitude_quaternion(self, s: Snapshot):
        """Build ATTITUDE_QUATERNION: FRD -> NED quaternion and body rates FRD [rad/s]."""
        q = s.q_frd2ned
        w = s.rates_frd
        return mavlink.MAVLink_attitude_quaternion_message(
            time_boot_ms=_ms(s.stamp_s), q1=q[0], q2=q[1], q3=q[2], q4=q[3],
            rollspeed=w[0], pitchspeed=w[1], yawspeed=w[2], repr_offset_q=[0.0, 0.0, 0.0, 0.0])

    def local_position_ned(self, s: Snapshot):
        """Build LOCAL_POSITION_NED: position from the start point and velocity [m, m/s; NED]."""
        p, v = s.pos_ned_local, s.vel_ned
        return mavlink.MAVLink_local_position_ned_message(
            time_boot_ms=_ms(s.stamp_s), x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2])

    def global_position_int(self, s: Snapshot):
        """Build GLOBAL_POSITION_INT (None before the first GPS fix)."""
        if not self.v.commander.booted(s.t_s):
            return None                      # no GPS fix yet (PX4: first one ~1.5 s after boot)
        lat, lon, alt = s.geodetic
        v = s.vel_ned
        rel = s.pos_enu[2] - self.v.commander.home_enu_m[2]
        return mavlink.MAVLink_global_position_int_message(
            time_boot_ms=_ms(s.stamp_s), lat=_i32(lat * 1e7), lon=_i32(lon * 1e7),
            alt=_i32(alt * 1000), relative_alt=_i32(rel * 1000),
            vx=_i32(v[0] * 100), vy=_i32(v[1] * 100), vz=_i32(v[2] * 100),
            hdg=_cdeg(s.euler_ned[2]))

    def gps_raw_int(self, s: Snapshot):
        """Build GPS_RAW_INT: a 3-D fix at the true position (None before the first fix)."""
        if not self.v.commander.booted(s.t_s):
            return None
        lat, lon, alt = s.geodetic
        v = s.vel_ned
        return mavlink.MAVLink_gps_raw_int_message(
            time_usec=_us(s.stamp_s), fix_type=3, lat=_i32(lat * 1e7), lon=_i32(lon * 1e7),
            alt=_i32(alt * 1000), eph=70, epv=110,
            vel=min(65535, int(math.hypot(v[0], v[1]) * 100)),
            cog=int(math.degrees(math.atan2(v[1], v[0])) * 100) % 36000, satellites_visible=10,
            alt_ellipsoid=_i32(alt * 1000), h_acc=900, v_acc=1780, vel_acc=400, hdg_acc=0, yaw=0)

    def highres_imu(self, s: Snapshot):
        """Build HIGHRES_IMU: specific force and rates (body FRD), standard-atmosphere pressure."""
        a = s.specific_force_frd
        w = s.rates_frd
        alt = self.v.origin.alt_amsl_m + s.pos_enu[2]
        pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return mavlink.MAVLink_highres_imu_message(
            time_usec=_us(s.stamp_s), xacc=a[0], yacc=a[1], zacc=a[2],
            xgyro=w[0], ygyro=w[1], zgyro=w[2], xmag=0.0, ymag=0.0, zmag=0.0,
            abs_pressure=pressure_hpa, diff_pressure=0.0, pressure_alt=alt, temperature=15.0,
            fields_updated=0x1A3F, id=0)

    def altitude(self, s: Snapshot):
        """Build ALTITUDE: AMSL, local, relative to home, and clearance above the ground [m]."""
        c = self.v.commander
        amsl = self.v.origin.alt_amsl_m + s.pos_enu[2]
        return mavlink.MAVLink_altitude_message(
            time_usec=_us(s.stamp_s), altitude_monotonic=amsl, altitude_amsl=amsl,
            altitude_local=-s.pos_ned_local[2], altitude_relative=s.pos_enu[2] - c.home_enu_m[2],
            altitude_terrain=math.nan, bottom_clearance=s.pos_enu[2] - c.ground_z_m)

    def vfr_hud(self, s: Snapshot):
        """Build VFR_HUD: ground speed, heading, throttle (armed only), altitude and climb."""
        v = s.vel_enu
        c = self.v.commander
        return mavlink.MAVLink_vfr_hud_message(
            airspeed=math.nan, groundspeed=math.hypot(v[0], v[1]),
            heading=int(math.degrees(s.euler_ned[2])) % 360,
            throttle=int(max(0.0, min(1.0, c.att_sp_thrust_norm)) * 100) if c.armed else 0,
            alt=self.v.origin.alt_amsl_m + s.pos_enu[2], climb=v[2])

    def attitude_target(self, s: Snapshot):
        """Build ATTITUDE_TARGET: the attitude setpoint in use (FRD -> NED) and its rates."""
        c = self.v.commander
        q = c.att_sp_q_frd2ned
        if q is None:
            q = frames.q_flu2enu_to_q_frd2ned(frames.euler_zyx_to_quat(*c.att_sp_euler_enu))
        r = c.rates_sp_frd
        return mavlink.MAVLink_attitude_target_message(
            time_boot_ms=_ms(max(0.0, c.att_sp_t_s - self.v.boot_offset_s)), type_mask=0,
            q=[float(x) for x in q],
            body_roll_rate=r[0], body_pitch_rate=r[1], body_yaw_rate=r[2],
            thrust=float(c.att_sp_thrust_norm))

    def position_target_local_ned(self, s: Snapshot):
        """Build PX4's POSITION_TARGET_LOCAL_NED echo of mc_pos_control's setpoint.

        As ``vehicle_local_position_setpoint``: the position setpoint, the velocity and
        acceleration setpoints the controller made of it, yaw and yaw rate; IGNORE bits for
        what is NaN.  Silent (None) until the controller ran.
        """
        c = self.v.commander
        ctl = c.pos_control
        if ctl is None:
            return None
        p = frames.enu_to_ned(np.subtract(c.pos_sp_enu, s.start_enu))
        v = frames.enu_to_ned(ctl.last_vel_sp)
        a = frames.enu_to_ned(ctl.last_acc_sp)
        yaw = c.pos_sp_yaw_enu
        yaw_ned = math.nan if math.isnan(yaw) else frames.euler_enu_to_ned(0.0, 0.0, yaw)[2]
        yaw_rate_ned = -c.pos_sp_yaw_rate_enu
        mask = 0
        for bit, value in enumerate([*p, *v, *a]):
            if not math.isfinite(value):
                mask |= 1 << bit
        if math.isnan(yaw_ned):
            mask |= 1024
        if math.isnan(yaw_rate_ned):
            mask |= 2048
        return mavlink.MAVLink_position_target_local_ned_message(
            time_boot_ms=_ms(max(0.0, c.pos_sp_t_s - self.v.boot_offset_s)),
            coordinate_frame=mavlink.MAV_FRAME_LOCAL_NED, type_mask=mask,
            x=p[0], y=p[1], z=p[2], vx=v[0], vy=v[1], vz=v[2], afx=a[0], afy=a[1], afz=a[2],
            yaw=yaw_ned, yaw_rate=yaw_rate_ned)

    def timesync(self, s: Snapshot):
        """Build a TIMESYNC request stamped with the vehicle time [ns]."""
        return mavlink.MAVLink_timesync_message(tc1=0, ts1=_us(s.stamp_s) * 1000)

    def battery_status(self, s: Snapshot):
        """Build BATTERY_STATUS: a full battery at a constant 16.2 V."""
        return mavlink.MAVLink_battery_status_message(
            id=0, battery_function=1, type=1, temperature=32767,
            voltages=[16200] + [65535] * 9, current_battery=-100, current_consumed=0,
            energy_consumed=-1, battery_remaining=100, time_remaining=0, charge_state=1,
            voltages_ext=[0, 0, 0, 0], mode=0, fault_bitmask=0)

    def home_position(self, s: Snapshot):
        """Build HOME_POSITION: geodetic and local (NED from start) home (None before boot)."""
        c = self.v.commander
        if not c.booted(s.t_s):
            return None                      # home not valid yet
        home = np.asarray(c.home_enu_m)
        o = self.v.origin
        lat, lon, alt = frames.enu_to_geodetic(home, o.lat_deg, o.lon_deg, o.alt_amsl_m)
        local = frames.enu_to_ned(home - s.start_enu)
        return mavlink.MAVLink_home_position_message(
            latitude=_i32(lat * 1e7), longitude=_i32(lon * 1e7), altitude=_i32(alt * 1000),
            x=local[0], y=local[1], z=local[2], q=[1.0, 0.0, 0.0, 0.0],
            approach_x=0.0, approach_y=0.0, approach_z=0.0, time_usec=_us(s.stamp_s))

    def autopilot_version(self, s: Snapshot):
        """Build AUTOPILOT_VERSION: PX4's capabilities and version words, this vehicle's uid."""
        return mavlink.MAVLink_autopilot_version_message(
            capabilities=AUTOPILOT_CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION,
            middleware_sw_version=FLIGHT_SW_VERSION, os_sw_version=OS_SW_VERSION, board_version=1,
            flight_custom_version=CUSTOM_VERSION, middleware_custom_version=CUSTOM_VERSION,
            os_custom_version=[0] * 8, vendor_id=0, product_id=0, uid=self.v.uid, uid2=[0] * 18)

    _builders = {
        mavlink.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
        mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
        mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
        mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
        mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
        mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
        mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
        mavlink.MAVLINK_MSG_ID_ALTITUDE: altitude,
        mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
        mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
        mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
        mavlink.MAVLINK_MSG_ID_TIMESYNC: timesync,
        mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
        mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    }


def statustext_chunks(severity: int, text: str, text_id: int):
    """STATUSTEXT messages for ``text``: 50-byte chunks sharing ``id``, ``chunk_seq`` 0, 1, ...

    PX4 numbers every text (id increments per text, single-chunk ones included).
    """
    raw = text.encode("utf-8")[:50 * 255]
    chunks = [raw[i:i + 50] for i in range(0, max(len(raw), 1), 50)]
    return [mavlink.MAVLink_statustext_message(severity=severity, text=c, id=text_id, chunk_seq=k)
            for k, c in enumerate(chunks)]

