"""Per-vehicle state from PX4 telemetry, mapped into the one mission ENU frame.

Sources: ATTITUDE_QUATERNION (``q`` body FRD -> local NED), LOCAL_POSITION_NED (position and
velocity in the vehicle's *own* local NED frame, whose origin is wherever that vehicle's EKF
started) and GLOBAL_POSITION_INT (WGS-84).

Every PX4 vehicle has its own local origin, so the local positions of two vehicles cannot be
compared directly.  Two ways to put them into the mission ENU frame:

``FrameMode.GEODETIC`` (default)
    While the vehicle stands still before take-off, :meth:`StateEstimator.align` computes the
    offset between its local frame and the mission frame from its geodetic position relative to
    the mission's geodetic origin (``frames.geodetic_to_enu``), averaged over the recent
    GLOBAL_POSITION_INT / LOCAL_POSITION_NED pairs.  In flight the smooth EKF local position plus
    that fixed offset is used (GLOBAL_POSITION_INT altitude jumps by 1-2 m after take-off on
    PX4, as recorded on PX4 SITL).  Vertically the vehicle's ground level at alignment
    is mission z = ``ground_z_enu_m`` (flat field; default), or, with ``vertical="geodetic"``,
    the AMSL difference to the origin.
``FrameMode.CONFIGURED``
    A per-vehicle configured position of the local NED origin in mission ENU
    (``origin_enu_m``): ``pos_enu = origin_enu_m + ned_to_enu(local_ned)``.  For fields with
    no GNSS agreement (indoor, RTK base per vehicle) or when each EKF origin is known.
"""

from __future__ import annotations

import collections
import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion import frames
from companion.velocity_blend import VelocityBlend
from flightcore.frames import GeodeticOrigin  # noqa: F401  (re-exported: offboard.wiring)


class FrameMode(enum.Enum):
    """How a vehicle's local NED frame is placed in the mission ENU frame."""

    GEODETIC = "geodetic"
    CONFIGURED = "configured"


@dataclass(frozen=True, slots=True)
class VehicleStateEstimate:
    """One vehicle's state in the mission frame (frozen; arrays must not be modified).

    Attributes
    ----------
    vehicle_id : mission id.
    t_s : companion clock time of the newest telemetry used [s].
    pos_enu_m : position [m; mission ENU].
    vel_enu_m_s : velocity [m/s; mission ENU]: LOCAL_POSITION_NED's, blended with the
        derivative of its position when the estimator has a velocity blend
        (:mod:`companion.velocity_blend`).
    acc_enu_m_s2 : acceleration [m/s^2; mission ENU], low-passed difference of the velocity.
    euler_rad : (roll, pitch, yaw) [rad; body FLU in ENU, Z-Y-X, yaw from East CCW].
    body_rate_flu_rad_s : angular rate [rad/s; body FLU].
    """

    vehicle_id: str
    t_s: float
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    acc_enu_m_s2: np.ndarray
    euler_rad: np.ndarray
    body_rate_flu_rad_s: np.ndarray


class StateEstimator:
    """Builds :class:`VehicleStateEstimate` from one vehicle's telemetry.

    Parameters
    ----------
    vehicle_id, sysid : the vehicle.
    mode : :class:`FrameMode`.
    origin : mission geodetic origin (GEODETIC mode).
    origin_enu_m : position of the vehicle's local NED origin [m; mission ENU] (CONFIGURED).
    ground_z_enu_m : mission z of the ground under the vehicle at alignment [m] (GEODETIC,
        vertical "ground").
    vertical : "ground" or "geodetic" (GEODETIC mode only).
    acc_filter_tau_s : time constant of the acceleration low-pass [s].
    velocity_blend_omega_rad_s : crossover of :class:`~companion.velocity_blend.VelocityBlend`
        (0: the reported velocity as it is).
    """

    def __init__(self, vehicle_id: str, sysid: int, *, mode: FrameMode = FrameMode.GEODETIC,
                 origin: GeodeticOrigin | None = None, origin_enu_m: Any = None,
                 ground_z_enu_m: float = 0.0, vertical: str = "ground",
                 acc_filter_tau_s: float = 0.05, velocity_blend_omega_rad_s: float = 0.0) -> None:
        if mode is FrameMode.GEODETIC and origin is None:
            raise ValueError(f"{vehicle_id}: FrameMode.GEODETIC needs the mission geodetic origin")
        if mode is FrameMode.CONFIGURED and origin_enu_m is None:
            raise ValueError(f"{vehicle_id}: FrameMode.CONFIGURED needs origin_enu_m")
        if vertical not in ("ground", "geodetic"):
            raise ValueError(f"vertical must be 'ground' or 'geodetic', got {vertical!r}")
        self.vehicle_id = vehicle_id
        self.sysid = int(sysid)
        self.mode = mode
        self.origin = origin
        self.ground_z_enu_m = float(ground_z_enu_m)
        self.vertical = vertical
        self._tau_s = acc_filter_tau_s
        self._offset_enu_m: np.ndarray | None = (
            np.asarray(origin_enu_m, dtype=float).copy() if mode is FrameMode.CONFIGURED else None)
        self._pairs: collections.deque[np.ndarray] = collections.deque(maxlen=25)
        # Hot path (~100 messages per vehicle-second, x K at sim_bridge --speed K): the
        # handlers keep plain floats; arrays are built in estimate(), at most once per update.
        self._local_ned: tuple[float, float, float] | None = None
        self._vel_ned: tuple[float, float, float] | None = None
        self._t_local_s = -math.inf
        self._q_frd2ned: tuple[float, float, float, float] | None = None   # as received
        self._rates_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._t_att_s = -math.inf
        self._acc_enu = [0.0, 0.0, 0.0]
        self._vel_prev: tuple[float, float, float, float] | None = None   # (t, v ENU)
        self._blend = (VelocityBlend(1, velocity_blend_omega_rad_s)
                       if velocity_blend_omega_rad_s > 0.0 else None)
        self._vel_enu_blended: np.ndarray | None = None
        self._updates = 0
        self._cached: tuple[int, VehicleStateEstimate] | None = None

    @property
    def aligned(self) -> bool:
        """True once the local->mission offset is known."""
        return self._offset_enu_m is not None

    @property
    def has_data(self) -> bool:
        """True once both a local position and an attitude arrived."""
        return self._local_ned is not None and self._q_frd2ned is not None

    @property
    def offset_enu_m(self) -> np.ndarray | None:
        """Mission ENU position of the vehicle's local NED origin [m] (None before align)."""
        return None if self._offset_enu_m is None else self._offset_enu_m.copy()

    def on_message(self, msg: Any, t_s: float) -> None:
        """Feed one message received at companion time ``t_s`` (other systems ignored)."""
        if msg.get_srcSystem() != self.sysid:
            return
        mtype = msg.get_type()
        if mtype == "LOCAL_POSITION_NED":
            x, y, z, vx, vy, vz = msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz
            if not math.isfinite(x + y + z + vx + vy + vz):     # any NaN / inf
                return
            t_v = msg.time_boot_ms * 1e-3
            ve, vn, vu = vy, vx, -vz                             # frames.ned_to_enu
            prev = self._vel_prev
            if prev is not None:
                dt = t_v - prev[0]
                if 0.0 < dt < 0.5:
                    a = dt / (self._tau_s + dt)
                    acc = self._acc_enu
                    acc[0] = acc[0] + a * ((ve - prev[1]) / dt - acc[0])
                    acc[1] = acc[1] + a * ((vn - prev[2]) / dt - acc[1])
                    acc[2] = acc[2] + a * ((vu - prev[3]) / dt - acc[2])
            self._vel_prev = (t_v, ve, vn, vu)
            if self._blend is not None:       # in the local frame: the offset is a constant
                self._vel_enu_blended = self._blend.update(
                    t_v, frames.ned_to_enu(np.array((x, y, z))), np.array((ve, vn, vu)))[0]
            self._local_ned, self._vel_ned, self._t_local_s = (x, y, z), (vx, vy, vz), t_s
            self._updates += 1
        elif mtype == "ATTITUDE_QUATERNION":
            q1, q2, q3, q4 = msg.q1, msg.q2, msg.q3, msg.q4
            n2 = q1 * q1 + q2 * q2 + q3 * q3 + q4 * q4
            rates_ok = math.isfinite(msg.rollspeed + msg.pitchspeed + msg.yawspeed)
            if math.isfinite(n2) and n2 > 0.25 and rates_ok:     # finite, norm > 0.5
                self._q_frd2ned = (q1, q2, q3, q4)
                self._rates_frd = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
                self._t_att_s = t_s
                self._updates += 1
        elif mtype == "GLOBAL_POSITION_INT" and self._offset_enu_m is None:
            # only align() uses the pairs: nothing to do once the offset is fixed
            if self._local_ned is None or (msg.lat == 0 and msg.lon == 0):
                return
            assert self.origin is not None
            geo_enu = frames.geodetic_to_enu(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3,
                                             self.origin.lat_deg, self.origin.lon_deg,
                                             self.origin.alt_amsl_m)
            self._pairs.append(geo_enu - frames.ned_to_enu(self._local_ned))

    def align(self) -> np.ndarray:
        """Fix the local->mission offset now (vehicle at rest on the ground); return it [m]."""
        if self.mode is FrameMode.CONFIGURED:
            assert self._offset_enu_m is not None
            return self._offset_enu_m.copy()
        if not self._pairs or self._local_ned is None:
            raise ValueError(f"{self.vehicle_id}: no GLOBAL_POSITION_INT + LOCAL_POSITION_NED "
                             "pair yet, cannot place the vehicle in the mission frame")
        offset = np.mean(np.array(self._pairs), axis=0)
        if self.vertical == "ground":
            offset[2] = self.ground_z_enu_m + float(self._local_ned[2])  # z_enu = -z_ned + off
        self._offset_enu_m = offset
        self._updates += 1                      # estimates made before are stale now
        return offset.copy()

    def estimate(self) -> VehicleStateEstimate:
        """Return the current state; align on first use if needed; ValueError without data.

        Between two telemetry updates the same (frozen) object is returned.
        """
        if not self.has_data:
            raise ValueError(f"{self.vehicle_id}: no LOCAL_POSITION_NED / ATTITUDE_QUATERNION yet")
        if self._offset_enu_m is None:
            self.align()
        cached = self._cached
        if cached is not None and cached[0] == self._updates:
            return cached[1]
        assert self._local_ned is not None and self._vel_ned is not None
        assert self._q_frd2ned is not None and self._offset_enu_m is not None
        q_flu2enu = frames.q_frd2ned_to_q_flu2enu(frames.quat_normalize(self._q_frd2ned))
        est = VehicleStateEstimate(
            vehicle_id=self.vehicle_id,
            t_s=max(self._t_local_s, self._t_att_s),
            pos_enu_m=frames.ned_to_enu(self._local_ned) + self._offset_enu_m,
            vel_enu_m_s=(frames.ned_to_enu(self._vel_ned) if self._vel_enu_blended is None
                         else self._vel_enu_blended.copy()),
            acc_enu_m_s2=np.array(self._acc_enu),
            euler_rad=np.array(frames.quat_to_euler_zyx(q_flu2enu)),
            body_rate_flu_rad_s=frames.frd_to_flu(self._rates_frd))
        self._cached = (self._updates, est)
        return est
