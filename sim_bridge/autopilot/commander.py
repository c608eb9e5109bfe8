"""Emulated PX4 Commander + Navigator.

It covers arming, modes, offboard proof-of-life and failsafe, auto modes (Hold, Takeoff, Land,
Return), land detection and auto-disarm.

Pure logic on simulated time ``t_s``: the caller feeds plant kinematics in ``update`` and gets
back the ``PlantCommand`` to apply.  STATUSTEXTs go out through the injected ``text`` callback
with PX4's wording (trailing tab included, as PX4 sends them).

Behaviour follows PX4 ``Commander.cpp``, ``UserModeIntention.cpp``, ``failsafe.cpp`` and the
SITL captures; every simplification is listed in ``docs/notes/sim_bridge.md``.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable

from sim_bridge.autopilot.modes import MavState, NavState, base_mode, control_flags
from sim_bridge.autopilot.params import ParamStore
from sim_bridge.autopilot.position_ctrl import PositionGains, position_control
from sim_bridge.autopilot.px4_position import (
    Px4PositionControl,
    Px4PositionParams,
    setpoint_valid,
)
from sim_bridge.autopilot.types import (
    PLANT_DISARMED,
    LandedState,
    MavResult,
    OffboardSetpoint,
    PlantCommand,
    PlantMode,
    PositionSetpoint,
    Severity,
    VehicleKinematics,
)

ARM_DENIED_TEXT = "Arming denied: Resolve system health failures first\t"
FORCE_MAGIC = 21196

# Land detector thresholds (PX4 MulticopterLandDetector uses similar orders of magnitude).
_LAND_AGL_M = 0.05
_LAND_VZ_M_S = 0.15
_LAND_HYST_S = 0.5
_TAKEOFF_AGL_M = 0.05
_TAKEOFF_VZ_M_S = 0.2
_IDLE_THRUST_FRACTION = 0.1     # of the weight: motors idling on the ground while armed
# mc_pos_control runs on each vehicle_local_position update: EKF2's filter period,
# EKF2_PREDICT_US = 10 ms by default (the autopilot tick is 5 ms)
POS_CONTROL_PERIOD_S = 0.01


class _RtlPhase(enum.Enum):
    CLIMB = 1
    RETURN = 2
    LAND = 3


class Commander:
    """One vehicle's flight-mode and arming state machine."""

    def __init__(self, params: ParamStore, mass_kg: float, gravity_m_s2: float,
                 start_pos_enu_m, start_yaw_rad: float, amsl_of_world_z0_m: float,
                 boot_ready_s: float, text: Callable[[int, str], None]) -> None:
        self.params = params
        self.mass_kg = mass_kg
        self.g = gravity_m_s2
        self.ground_z_m = 0.0                    # the plant's ground plane (Fleet: z >= 0)
        self.amsl_z0_m = amsl_of_world_z0_m
        self.boot_ready_s = boot_ready_s
        self._text = text
        self.armed = False
        self.nav = NavState.HOLD                 # what HEARTBEAT shows
        self.intended = NavState.HOLD            # user intention (PX4 UserModeIntention)
        self.nav_after_disarm = NavState.HOLD
        self.failsafe = False
        self.terminated = False
        self.landed = True
        self.have_taken_off = False
        self.armed_t_s = 0.0
        self._landed_candidate_t: float | None = None
        self._landed_t_s = 0.0
        self.home_enu_m = [float(v) for v in start_pos_enu_m]
        self.home_yaw_rad = start_yaw_rad
        # the newest offboard setpoint of either stream: its offboard_control_mode flags
        # choose the controller (PX4: position > velocity > acceleration > attitude > rates)
        self.last_offboard: OffboardSetpoint | PositionSetpoint | None = None
        # PX4's trajectory_setpoint: the newest position setpoint received *in* Offboard
        self.trajectory_sp: PositionSetpoint | None = None
        # mc_pos_control of the offboard position stream (None until it first runs: PX4's
        # POSITION_TARGET_LOCAL_NED stream is silent while its topic is not advertised)
        self.pos_control: Px4PositionControl | None = None
        self.pos_sp_t_s = 0.0
        self.pos_sp_enu: tuple[float, float, float] = (math.nan, math.nan, math.nan)
        self.pos_sp_yaw_enu = math.nan
        self.pos_sp_yaw_rate_enu = math.nan
        self.invalid_position_setpoints = 0
        self._pos_cmd: PlantCommand | None = None
        self._pos_run_t_s = 0.0
        # collective thrust [N] at normalised thrust 1 (the px4 inner loop, linear in the
        # motor command); None: PX4's hover model (set by the vehicle)
        self.thrust_full_n: float | None = None
        self.offboard_attitude_flag = False      # latched offboard_control_mode.attitude
        self.last_gcs_heartbeat_t: float | None = None
        self._gains = PositionGains()
        self._hold_pos: list[float] | None = None
        self._hold_yaw = start_yaw_rad
        self._takeoff_alt_agl: float | None = None
        self._takeoff_requested_alt_agl: float | None = None
        self._takeoff_started = False
        self._rtl_phase = _RtlPhase.CLIMB
        self._rtl_alt_z: float = 0.0
        self._land_xy: tuple[float, float] | None = None
        self._last_cmd = PLANT_DISARMED
        self._last_update_t = 0.0
        self._dt_s = 0.0
        self._takeoff_ref_z = 0.0
        # Attitude setpoint of the last tick, for the ATTITUDE_TARGET echo.
        self.att_sp_t_s = 0.0
        self.att_sp_euler_enu: tuple[float, float, float] = (0.0, 0.0, start_yaw_rad)
        self.att_sp_thrust_norm = 0.0
        self.att_sp_q_frd2ned: tuple[float, float, float, float] | None = None
        self.rates_sp_frd: tuple[float, float, float] = (0.0, 0.0, 0.0)

    # --- derived state --------------------------------------------------------------------

    def booted(self, t_s: float) -> bool:
        """Tell whether the emulated boot is over at ``t_s`` (``boot_ready_s`` reached)."""
        return t_s >= self.boot_ready_s

    def offboard_signal_ok(self, t_s: float) -> bool:
        """Tell whether an offboard setpoint arrived within ``COM_OF_LOSS_T`` before ``t_s``."""
        sp = self.last_offboard
        return sp is not None and t_s < sp.t_s + self.params.f("COM_OF_LOSS_T")

    def arming_denials(self, t_s: float, nav: NavState | None = None) -> list[str]:
        """Reasons PX4's arming checks would fail in ``nav`` (empty: can arm)."""
        nav = self.nav if nav is None else nav
        reasons = []
        if not self.booted(t_s):
            reasons.append("Preflight Fail: system not ready")
        if nav.needs_manual:
            reasons.append("No manual control input")
        if nav in (NavState.LAND, NavState.RTL):
            reasons.append("Mode prevents arming")
        if nav is NavState.OFFBOARD and not self.offboard_signal_ok(t_s):
            reasons.append("No offboard signal")
        if int(self.params.get("NAV_DLL_ACT")) > 0:
            hb = self.last_gcs_heartbeat_t
            if hb is None or t_s > hb + self.params.f("COM_DL_LOSS_T"):
                reasons.append("No connection to the ground control station")
        return reasons

    def can_run(self, nav: NavState, t_s: float) -> bool:
        """Mode requirements while armed (``UserModeIntention::change`` uses ``canRun``)."""
        if nav.needs_manual:
            return False
        if nav is NavState.OFFBOARD:
            return self.offboard_signal_ok(t_s)
        return True

    def base_mode(self) -> int:
        """Return HEARTBEAT.base_mode: the control flags of the mode, and the armed flag."""
        return base_mode(control_flags(self.nav, self.offboard_attitude_flag), self.armed)

    def custom_mode(self) -> int:
        """Return HEARTBEAT.custom_mode: PX4's (main, sub) mode word of the nav state."""
        return self.nav.custom_mode

    def system_status(self, t_s: float) -> int:
        """Return HEARTBEAT.system_status (MAV_STATE) at ``t_s``, as PX4 reports it."""
        if self.terminated:
            return MavState.FLIGHT_TERMINATION
        if self.armed:
            return MavState.CRITICAL if self.failsafe else MavState.ACTIVE
        if not self.arming_denials(t_s):
            return MavState.STANDBY
        return MavState.UNINIT

    def landed_state(self) -> LandedState:
        """Return EXTENDED_SYS_STATE.landed_state: on ground, taking off, in air or landing."""
        if self.landed:
            return LandedState.ON_GROUND
        if self.nav is NavState.TAKEOFF:
            return LandedState.TAKEOFF
        rtl_landing = self.nav is NavState.RTL and self._rtl_phase is _RtlPhase.LAND
        if self.nav is NavState.LAND or rtl_landing:
            return LandedState.LANDING
        return LandedState.IN_AIR

    # --- inputs ---------------------------------------------------------------------------

    def on_gcs_heartbeat(self, t_s: float) -> None:
        """Note a GCS HEARTBEAT at ``t_s`` (for the GCS link-loss failsafe)."""
        self.last_gcs_heartbeat_t = t_s

    def on_offboard_setpoint(self, sp: OffboardSetpoint | PositionSetpoint) -> None:
        """Proof of life (``offboard_control_mode``) plus the setpoint itself."""
        self.last_offboard = sp
        # control_mode.cpp: position / velocity / acceleration control enable the attitude
        # controller too (HEARTBEAT base_mode shows STABILIZE, 0x91 armed)
        self.offboard_attitude_flag = sp.attitude or isinstance(sp, PositionSetpoint)
        if isinstance(sp, PositionSetpoint) and sp.in_offboard:
            self.trajectory_sp = sp

    # --- commands -------------------------------------------------------------------------

    def arm(self, t_s: float, kin: VehicleKinematics) -> MavResult:
        """Arm if PX4's arming checks pass (else TEMPORARILY_REJECTED and PX4's STATUSTEXT)."""
        if self.armed:
            return MavResult.ACCEPTED
        if self.arming_denials(t_s):
            # MAVLink arming always runs the checks, even with 21196 (Commander::arm).
            self._text(Severity.CRITICAL, ARM_DENIED_TEXT)
            return MavResult.TEMPORARILY_REJECTED
        self.armed = True
        self.terminated = False
        self.armed_t_s = t_s
        self.have_taken_off = False
        self.failsafe = False
        self.home_enu_m = [float(v) for v in kin.pos_enu_m]   # COM_HOME_EN: home on arming
        self.home_yaw_rad = float(kin.euler_rad[2])
        self._hold_pos = None
        self._text(Severity.INFO, "Armed by external command\t")
        if self.nav is NavState.TAKEOFF:
            self._begin_takeoff(t_s, kin)
        return MavResult.ACCEPTED

    def disarm(self, t_s: float, forced: bool) -> MavResult:
        """Disarm; in the air only if ``forced`` (the 21196 magic number), as PX4."""
        if not self.armed:
            return MavResult.ACCEPTED
        if not self.landed and not forced:
            self._text(Severity.CRITICAL, "Disarming denied: not landed\t")
            return MavResult.TEMPORARILY_REJECTED
        self._disarm("external command")
        return MavResult.ACCEPTED

    def terminate(self, t_s: float) -> MavResult:
        """Flight termination: cut the motors of an armed vehicle for good (DENIED if disarmed)."""
        if not self.armed:
            return MavResult.DENIED
        self._disarm("flight termination")
        self.terminated = True
        return MavResult.ACCEPTED

    def set_mode(self, t_s: float, nav: NavState, kin: VehicleKinematics,
                 force: bool = False) -> MavResult:
        """User mode change (DO_SET_MODE / SET_MODE / NAV_* commands)."""
        if self.armed and not force and not self.can_run(nav, t_s):
            return MavResult.TEMPORARILY_REJECTED
        self.failsafe = False                      # clearOn(OnModeChangeOrDisarm)
        self.intended = nav
        if nav not in (NavState.LAND, NavState.RTL, NavState.TAKEOFF):
            self.nav_after_disarm = nav
        self._enter(nav, t_s, kin)
        return MavResult.ACCEPTED

    def takeoff(self, t_s: float, alt_amsl_m: float, kin: VehicleKinematics) -> MavResult:
        """Enter Takeoff to ``alt_amsl_m`` [m AMSL] (NaN: PX4's default takeoff altitude)."""
        if math.isfinite(alt_amsl_m):
            self._takeoff_requested_alt_agl = alt_amsl_m - (self.amsl_z0_m + self.ground_z_m)
        else:
            self._takeoff_requested_alt_agl = None
        return self.set_mode(t_s, NavState.TAKEOFF, kin)

    def land(self, t_s: float, kin: VehicleKinematics) -> MavResult:
        """Enter Land at the current position, even where the mode's checks would refuse it."""
        result = self.set_mode(t_s, NavState.LAND, kin, force=True)
        self._text(Severity.INFO, "Landing at current position\t")
        return result

    # --- mode entry -----------------------------------------------------------------------

    def _enter(self, nav: NavState, t_s: float, kin: VehicleKinematics) -> None:
        if nav is not self.nav:
            # a fresh mc_pos_control run per Offboard entry (its integral starts at zero), and
            # no trajectory setpoint until one arrives in the new mode
            self.trajectory_sp = None
            self.pos_control = None
        self.nav = nav
        pos = kin.pos_enu_m
        if nav is NavState.HOLD:
            self._hold_pos = None if self.landed else [float(pos[0]), float(pos[1]), float(pos[2])]
            self._hold_yaw = float(kin.euler_rad[2])
        elif nav is NavState.TAKEOFF:
            self._takeoff_started = False
            if self.armed:
                self._begin_takeoff(t_s, kin)
        elif nav is NavState.LAND:
            self._land_xy = (float(pos[0]), float(pos[1]))
            self._hold_yaw = float(kin.euler_rad[2])
        elif nav is NavState.RTL:
            self._begin_rtl(kin)

    def _begin_takeoff(self, t_s: float, kin: VehicleKinematics) -> None:
        if self._takeoff_requested_alt_agl is None:
            alt = self.params.f("MIS_TAKEOFF_ALT")
            self._text(Severity.INFO, f"Using default takeoff altitude: {alt:.1f} m\t")
        else:
            alt = self._takeoff_requested_alt_agl
        self._takeoff_alt_agl = alt
        self._takeoff_started = True
        pos = kin.pos_enu_m
        self._hold_pos = [float(pos[0]), float(pos[1]), self.ground_z_m + alt]
        self._hold_yaw = float(kin.euler_rad[2])
        self._takeoff_ref_z = float(pos[2])

    def _begin_rtl(self, kin: VehicleKinematics) -> None:
        pos = kin.pos_enu_m
        home = self.home_enu_m
        if self.landed:
            self._rtl_phase = _RtlPhase.LAND
            self._land_xy = (float(pos[0]), float(pos[1]))
            return
        dist = math.hypot(pos[0] - home[0], pos[1] - home[1])
        cone = math.radians(float(self.params.get("RTL_CONE_ANG")))
        cone_alt = dist / math.tan(cone) if cone > 0 else math.inf
        rel = max(self.params.f("RTL_DESCEND_ALT"), cone_alt)
        rel = min(rel, self.params.f("RTL_RETURN_ALT"))
        self._rtl_alt_z = max(float(pos[2]), home[2] + rel)
        self._rtl_phase = _RtlPhase.CLIMB
        self._hold_yaw = float(kin.euler_rad[2])
        amsl = self.amsl_z0_m + self._rtl_alt_z
        self._text(Severity.INFO, f"RTL: start return at {amsl:.0f} m "
                                  f"({self._rtl_alt_z - home[2]:.0f} m above destination)\t")

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe = False
        self._takeoff_started = False
        self._text(Severity.INFO, f"Disarmed by {reason}\t")
        self.pos_control = None
        self.trajectory_sp = None
        # PX4 returns to the last user mode that does not prevent arming and is not takeoff.
        self.nav = self.intended = self.nav_after_disarm
        self._hold_pos = None

    # --- periodic update ------------------------------------------------------------------

    def update(self, t_s: float, kin: VehicleKinematics) -> PlantCommand:
        """Advance the state machine to ``t_s`` and return the plant setpoint."""
        self._dt_s = max(0.0, t_s - self._last_update_t)
        self._last_update_t = t_s
        self._land_detector(t_s, kin)
        if self.armed:
            self._failsafe_checks(t_s, kin)
        if self.armed:
            self._auto_disarm(t_s)
        if not self.armed:
            cmd = PLANT_DISARMED
            self._record_sp(t_s, (0.0, 0.0, float(kin.euler_rad[2])), 0.0)
        elif self.nav is NavState.OFFBOARD:
            cmd = self._offboard_command(t_s, kin)
        else:
            cmd = self._auto_command(t_s, kin)
        self._last_cmd = cmd
        return cmd

    def _land_detector(self, t_s: float, kin: VehicleKinematics) -> None:
        agl = float(kin.pos_enu_m[2]) - self.ground_z_m
        vz = float(kin.vel_enu_m_s[2])
        weight = self.mass_kg * self.g
        if self.landed:
            if agl > _TAKEOFF_AGL_M or vz > _TAKEOFF_VZ_M_S:
                self.landed = False
                self._landed_candidate_t = None
                if self.armed:
                    self.have_taken_off = True
                    self._text(Severity.INFO, "Takeoff detected\t")
            return
        low_thrust = (self._last_cmd.mode is PlantMode.DISARMED
                      or self._last_cmd.thrust_n < 0.95 * weight)
        if agl < _LAND_AGL_M and abs(vz) < _LAND_VZ_M_S and low_thrust:
            if self._landed_candidate_t is None:
                self._landed_candidate_t = t_s
            elif t_s - self._landed_candidate_t >= _LAND_HYST_S:
                self.landed = True
                self._landed_t_s = t_s
                if self.armed:
                    self._text(Severity.INFO, "Landing detected\t")
        else:
            self._landed_candidate_t = None

    def _failsafe_checks(self, t_s: float, kin: VehicleKinematics) -> None:
        if self.failsafe or self.intended is not NavState.OFFBOARD:
            return
        if self.offboard_signal_ok(t_s):
            return
        action = int(self.params.get("COM_OBL_RC_ACT"))
        if action in (0, 1, 2):      # Position / Altitude / Stabilized need RC -> NAV_RCL_ACT
            action = {1: 5, 2: 3, 3: 4, 5: 6, 6: 7}.get(int(self.params.get("NAV_RCL_ACT")), 5)
        self.failsafe = True
        self._text(Severity.CRITICAL, "Failsafe activated\t")
        if action == 6:
            self.terminate(t_s)
        elif action == 7:
            self._disarm("failsafe")
        else:
            target = {3: NavState.RTL, 4: NavState.LAND}.get(action, NavState.HOLD)
            self._enter(target, t_s, kin)

    def _auto_disarm(self, t_s: float) -> None:
        if self.have_taken_off:
            delay = self.params.f("COM_DISARM_LAND")
            if delay > 0 and self.landed and t_s - self._landed_t_s >= delay:
                self._disarm("landing")
        else:
            delay = self.params.f("COM_DISARM_PRFLT")
            if delay > 0 and self.landed and \
                    t_s - self.armed_t_s >= delay + self.params.f("COM_SPOOLUP_TIME"):
                self._disarm("auto preflight disarming")

    def _offboard_command(self, t_s: float, kin: VehicleKinematics) -> PlantCommand:
        sp = self.last_offboard
        if sp is None:
            return self._idle(t_s, self.att_sp_euler_enu[2])
        if isinstance(sp, PositionSetpoint):
            return self._offboard_position(t_s, kin)
        if sp.attitude:
            assert sp.euler_enu_rad is not None        # decoded with every attitude setpoint
            self.att_sp_t_s = sp.t_s
            self.att_sp_q_frd2ned = sp.q_frd2ned_wxyz
            self.att_sp_thrust_norm = sp.thrust_norm
            self.att_sp_euler_enu = sp.euler_enu_rad
            if sp.body_rates:
                self.rates_sp_frd = sp.body_rates_frd_rad_s
            return PlantCommand(PlantMode.ATTITUDE, sp.thrust_n, sp.euler_enu_rad)
        self.rates_sp_frd = sp.body_rates_frd_rad_s
        return PlantCommand(PlantMode.RATES, sp.thrust_n, sp.body_rates_flu_rad_s)

    def _position_params(self) -> Px4PositionParams:
        """Collect PX4's MPC_* parameters for the position controller.

        The hover thrust is PX4's converged hover-thrust estimate (MPC_USE_HTE): the plant's
        true one when its thrust is linear in the command.
        """
        f = self.params.f
        hover = (self.mass_kg * self.g / self.thrust_full_n if self.thrust_full_n
                 else f("MPC_THR_HOVER"))
        return Px4PositionParams(
            mpc_xy_p=f("MPC_XY_P"), mpc_z_p=f("MPC_Z_P"), mpc_xy_vel_p_acc=f("MPC_XY_VEL_P_ACC"),
            mpc_xy_vel_i_acc=f("MPC_XY_VEL_I_ACC"), mpc_xy_vel_d_acc=f("MPC_XY_VEL_D_ACC"),
            mpc_z_vel_p_acc=f("MPC_Z_VEL_P_ACC"), mpc_z_vel_i_acc=f("MPC_Z_VEL_I_ACC"),
            mpc_z_vel_d_acc=f("MPC_Z_VEL_D_ACC"), mpc_xy_vel_max=f("MPC_XY_VEL_MAX"),
            mpc_z_vel_max_up=f("MPC_Z_VEL_MAX_UP"), mpc_z_vel_max_dn=f("MPC_Z_VEL_MAX_DN"),
            mpc_tiltmax_air_deg=f("MPC_TILTMAX_AIR"), mpc_thr_min=f("MPC_THR_MIN"),
            mpc_thr_max=f("MPC_THR_MAX"), mpc_thr_hover=hover,
            mpc_thr_xy_marg=f("MPC_THR_XY_MARG"))

    def _offboard_position(self, t_s: float, kin: VehicleKinematics) -> PlantCommand:
        """PX4's mc_pos_control on the trajectory setpoint, into the plant's attitude loop.

        No setpoint yet in this Offboard entry, or an invalid one (an axis with nothing, x
        without y): PX4's failsafe setpoint, "stop and wait" (zero velocity on every axis).
        """
        if self.pos_control is None:
            self.pos_control = Px4PositionControl(self._position_params())
            self._pos_cmd = None
            self._pos_run_t_s = t_s
        elif self._pos_cmd is not None and t_s - self._pos_run_t_s < POS_CONTROL_PERIOD_S - 1e-9:
            return self._pos_cmd                # between two local-position updates
        ctl = self.pos_control
        dt_s, self._pos_run_t_s = t_s - self._pos_run_t_s, t_s
        traj = self.trajectory_sp
        yaw_now = float(kin.euler_rad[2])
        nan3 = (math.nan, math.nan, math.nan)
        if traj is not None and setpoint_valid(traj.pos_enu_m, traj.vel_enu_m_s,
                                               traj.acc_enu_m_s2):
            pos_sp, vel_sp, acc_sp = traj.pos_enu_m, traj.vel_enu_m_s, traj.acc_enu_m_s2
            yaw_sp, yaw_rate = traj.yaw_enu_rad, traj.yaw_rate_enu_rad_s
        else:
            if traj is not None:
                self.invalid_position_setpoints += 1
            pos_sp, vel_sp, acc_sp = nan3, (0.0, 0.0, 0.0), nan3
            yaw_sp, yaw_rate = math.nan, math.nan
        if math.isnan(yaw_sp):
            # PX4 holds the current yaw; a yaw rate is the attitude loop's feed-forward, here
            # integrated over the tick (the plant's attitude loop takes no rate feed-forward)
            yaw_sp = yaw_now + (0.0 if math.isnan(yaw_rate) else yaw_rate * POS_CONTROL_PERIOD_S)
        thrust_norm, euler = ctl.update(dt_s, kin.pos_enu_m, kin.vel_enu_m_s,
                                        pos_sp, vel_sp, acc_sp, yaw_sp)
        self.pos_sp_t_s = t_s
        self.pos_sp_enu = (float(pos_sp[0]), float(pos_sp[1]), float(pos_sp[2]))
        self.pos_sp_yaw_enu = yaw_sp
        self.pos_sp_yaw_rate_enu = yaw_rate
        thrust_n = (thrust_norm * self.thrust_full_n if self.thrust_full_n
                    else thrust_norm * self.mass_kg * self.g / self.params.f("MPC_THR_HOVER"))
        self.att_sp_t_s = t_s
        self.att_sp_euler_enu = euler
        self.att_sp_q_frd2ned = None
        self.att_sp_thrust_norm = thrust_norm
        self.rates_sp_frd = (0.0, 0.0, 0.0)
        self._pos_cmd = PlantCommand(PlantMode.ATTITUDE, thrust_n, euler)
        return self._pos_cmd

    def _idle(self, t_s: float, yaw: float) -> PlantCommand:
        thrust = _IDLE_THRUST_FRACTION * self.mass_kg * self.g
        euler = (0.0, 0.0, yaw)
        self._record_sp(t_s, euler, thrust)
        return PlantCommand(PlantMode.ATTITUDE, thrust, euler)

    def _record_sp(self, t_s: float, euler, thrust_n: float) -> None:
        self.att_sp_t_s = t_s
        self.att_sp_euler_enu = euler
        self.att_sp_q_frd2ned = None
        weight = self.mass_kg * self.g
        self.att_sp_thrust_norm = thrust_n * self.params.f("MPC_THR_HOVER") / weight

    def _track(self, t_s: float, kin: VehicleKinematics, pos_ref, vel_ff) -> PlantCommand:
        gains = self._gains
        thrust, euler = position_control(kin.pos_enu_m, kin.vel_enu_m_s, pos_ref, vel_ff,
                                         self._hold_yaw, self.mass_kg, self.g, gains)
        self._record_sp(t_s, euler, thrust)
        return PlantCommand(PlantMode.ATTITUDE, thrust, euler)

    def _land_speed(self, agl: float) -> float:
        slow = self.params.f("MPC_LAND_SPEED")
        fast = max(slow, self.params.f("MPC_Z_VEL_MAX_DN"))
        alt1, alt2 = self.params.f("MPC_LAND_ALT1"), self.params.f("MPC_LAND_ALT2")
        if agl >= alt1:
            return fast
        if agl <= alt2:
            return slow
        return slow + (fast - slow) * (agl - alt2) / max(alt1 - alt2, 1e-6)

    def _auto_command(self, t_s: float, kin: VehicleKinematics) -> PlantCommand:
        pos = kin.pos_enu_m
        yaw = self._hold_yaw
        self._gains = PositionGains(max_vel_xy_m_s=self.params.f("MPC_XY_CRUISE"),
                                    max_vel_up_m_s=self.params.f("MPC_Z_VEL_MAX_UP"))
        nav = self.nav
        if nav is NavState.TAKEOFF:
            if not self._takeoff_started:
                self._begin_takeoff(t_s, kin)
            if t_s - self.armed_t_s < self.params.f("COM_SPOOLUP_TIME"):
                return self._idle(t_s, yaw)
            speed = self.params.f("MPC_TKO_SPEED")
            target = self._hold_pos
            assert target is not None and self._takeoff_alt_agl is not None   # _begin_takeoff
            self._takeoff_ref_z = min(target[2], self._takeoff_ref_z + speed * self._dt_s)
            agl = float(pos[2]) - self.ground_z_m
            if agl >= self._takeoff_alt_agl - self.params.f("NAV_MC_ALT_RAD"):
                # Takeoff complete: Commander switches to Hold (COM_TAKEOFF_ACT=0).
                self.nav = self.intended = self.nav_after_disarm = NavState.HOLD
                return self._track(t_s, kin, target, (0.0, 0.0, 0.0))
            ff = speed if self._takeoff_ref_z < target[2] else 0.0
            ref = (target[0], target[1], self._takeoff_ref_z)
            return self._track(t_s, kin, ref, (0.0, 0.0, ff))
        if nav is NavState.HOLD:
            if self._hold_pos is None:
                if self.landed:
                    return self._idle(t_s, yaw)
                self._hold_pos = [float(pos[0]), float(pos[1]), float(pos[2])]
            return self._track(t_s, kin, self._hold_pos, (0.0, 0.0, 0.0))
        if nav is NavState.RTL:
            home = self.home_enu_m
            if self._rtl_phase is _RtlPhase.CLIMB:
                if float(pos[2]) >= self._rtl_alt_z - 0.5:
                    self._rtl_phase = _RtlPhase.RETURN
                ref = (float(pos[0]), float(pos[1]), self._rtl_alt_z)
                return self._track(t_s, kin, ref, (0.0, 0.0, 0.0))
            if self._rtl_phase is _RtlPhase.RETURN:
                if math.hypot(pos[0] - home[0], pos[1] - home[1]) < 1.0 and \
                        math.hypot(kin.vel_enu_m_s[0], kin.vel_enu_m_s[1]) < 0.5:
                    self._rtl_phase = _RtlPhase.LAND
                    self._land_xy = (home[0], home[1])
                    self._text(Severity.INFO, "RTL: land at destination\t")
                return self._track(t_s, kin, (home[0], home[1], self._rtl_alt_z), (0.0, 0.0, 0.0))
            return self._descend(t_s, kin)
        if nav is NavState.LAND:
            return self._descend(t_s, kin)
        return self._idle(t_s, yaw)

    def _descend(self, t_s: float, kin: VehicleKinematics) -> PlantCommand:
        if self.landed:
            return self._idle(t_s, self._hold_yaw)
        agl = float(kin.pos_enu_m[2]) - self.ground_z_m
        xy = self._land_xy or (float(kin.pos_enu_m[0]), float(kin.pos_enu_m[1]))
        return self._track(t_s, kin, (xy[0], xy[1], math.nan), (0.0, 0.0, -self._land_speed(agl)))
