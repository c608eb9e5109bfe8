"""``SimBridge``: N emulated PX4 vehicles on the F450 ``Fleet`` plant, served over UDP.

One thread runs one loop for all vehicles.  Each tick (``tick_s``, default 4 ms simulated):

1. receive and handle every pending datagram (commands, setpoints, params ...);
2. the commander of each vehicle turns its mode + setpoint into a plant setpoint;
3. ``Fleet.step`` advances the physics (``tick_s * physics_rate_hz`` RK4 steps, one numba call);
4. telemetry due at the new time is built and sent.

Pacing: simulated time runs ``speed`` times faster than wall time (``math.inf``: as fast as
the machine allows).  Lockstep: at every ``lockstep_period_s`` boundary t_k the loop waits
until every *streaming* vehicle (one whose offboard client sent a setpoint within
COM_OF_LOSS_T) has its setpoint for that period, or ``lockstep_timeout_s`` of wall time has
passed (``lockstep_strict``: every vehicle, from the first boundary after t = 0, so that
the client paces the whole run).  "Its setpoint for the period" is a SET_ATTITUDE_TARGET
whose ``time_boot_ms`` is >= t_k (clients stamp it with the vehicle time of the telemetry
they answer); for clients that stamp their own clock, any new setpoint.  With a
deterministic client the run is then reproducible for a seed.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import selectors
import socket
import threading
import time
from collections import Counter, deque

import numpy as np

from flightcore import frames
from flightcore.errors import ConfigError
from sim_bridge.autopilot.estimator import EstimatorConfig
from sim_bridge.autopilot.inner_loop import InnerLoopConfig
from sim_bridge.autopilot.modes import NavState
from sim_bridge.autopilot.telemetry import GCS_RATES_HZ, ONBOARD_RATES_HZ, GeodeticOrigin
from sim_bridge.autopilot.types import PlantMode
from sim_bridge.autopilot.vehicle import EmulatedVehicle, VehicleLink
from sim_bridge.background import BackgroundLoop
from sim_bridge.config import BridgeConfig, wind_table_of
from sim_bridge.dynamics import QuadrotorParams, wind_from_config
from sim_bridge.dynamics.quadrotor import ATTITUDE, DISARMED, RATES, Fleet
from sim_bridge.dynamics.wind import WIND_TABLE, KernelWind
from sim_bridge.endpoint import UdpEndpoint

log = logging.getLogger("sim_bridge")

#: A paced loop that fell further behind its wall-clock target than this [wall s] drops the
#: lag (re-anchors) rather than running the missed ticks back to back.
MAX_CATCH_UP_WALL_S = 0.05


def _inner_loop(cfg: BridgeConfig) -> InnerLoopConfig:
    """Build the configuration's inner loop: its kind and gains (``inner_loop_gains``)."""
    gains = dict(cfg.inner_loop_gains or {})
    if "kind" in gains:
        raise ConfigError("inner_loop_gains.kind", "set the kind with inner_loop")
    try:
        return InnerLoopConfig(kind=cfg.inner_loop, **gains)
    except TypeError as exc:          # an unknown field name
        raise ConfigError("inner_loop_gains", str(exc)) from None


def _wind(cfg: BridgeConfig):
    """Build the plant's disturbance: ``wind_table_file`` if set, else the ``wind`` mapping."""
    if cfg.wind_table_file is not None:
        table = wind_table_of(cfg.wind_table_file)
        return KernelWind("table", WIND_TABLE, np.array([cfg.wind_table_dt_s]), table)
    wind_cfg = dict(cfg.wind) if cfg.wind else None
    if wind_cfg and wind_cfg.get("model") in ("gusts", "dryden_like"):
        wind_cfg.setdefault("seed", cfg.seed)
    return wind_from_config(wind_cfg)


def _estimator(cfg: BridgeConfig) -> EstimatorConfig:
    seed = cfg.seed if cfg.estimator_seed is None else cfg.estimator_seed
    est = EstimatorConfig(kind=cfg.estimator_kind(), seed=seed)
    return est.scaled(cfg.estimator_scale) if cfg.estimator_scale != 1.0 else est


def _plant_params(params: QuadrotorParams, mass_factor: float) -> QuadrotorParams:
    """Return the physics' airframe: ``params``, mass scaled (the autopilot keeps the nominal)."""
    if mass_factor == 1.0:
        return params
    return dataclasses.replace(params, mass_kg=params.mass_kg * mass_factor)


class SimBridge(BackgroundLoop):
    """Library entry point (``--sitl`` uses it).  ``start()`` opens sockets and runs a thread.

    Usage::

        with SimBridge(BridgeConfig(n_vehicles=3, speed=5.0)) as bridge:
            ...  # clients connect to udpin:0.0.0.0:14540+i
    """

    thread_name = "sim_bridge"

    def __init__(self, config: BridgeConfig, vehicle_params: QuadrotorParams | None = None) -> None:
        self.config = config
        self.vehicle_params = vehicle_params or config.vehicle_params or QuadrotorParams()
        cfg = config
        starts = np.array(cfg.start_positions(), dtype=float)
        yaws = np.array(cfg.start_yaws(), dtype=float)
        origins = np.array(cfg.local_origins(), dtype=float)
        self.fleet = Fleet(_plant_params(self.vehicle_params, cfg.mass_factor), _wind(cfg),
                           starts, yaws, _inner_loop(cfg), cfg.physics_rate_hz,
                           estimator=_estimator(cfg), motor_efficiency=(
                               None if cfg.motor_efficiency is None
                               else np.array(cfg.motor_efficiency, dtype=float)))
        # setpoint_delay_ticks: FIFO of the offboard plant commands per vehicle
        self._delayed: list[deque] = [deque() for _ in range(cfg.n_vehicles)]
        self.origin = GeodeticOrigin(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_amsl_m)
        self._steps_per_tick = int(round(cfg.tick_s * cfg.physics_rate_hz))
        self.vehicles: list[EmulatedVehicle] = []
        self.endpoints: list[list[tuple[UdpEndpoint, VehicleLink]]] = []
        rng = np.random.default_rng(cfg.seed)
        for i in range(cfg.n_vehicles):
            sysid = cfg.sysid(i)
            links = [VehicleLink("offboard", ONBOARD_RATES_HZ)]
            eps = [UdpEndpoint(f"vehicle{i}/offboard", cfg.local_base_port + i, cfg.remote_host,
                               cfg.remote_base_port + i, sysid, bind_host=cfg.bind_host)]
            if cfg.gcs_remote_port is not None:
                links.append(VehicleLink("gcs", GCS_RATES_HZ))
                local = cfg.gcs_local_base_port + i if cfg.gcs_local_base_port else 0
                eps.append(UdpEndpoint(f"vehicle{i}/gcs", local, cfg.remote_host,
                                       cfg.gcs_remote_port, sysid, bind_host=cfg.bind_host))
            v = EmulatedVehicle(i, sysid, self.vehicle_params.mass_kg,
                                self.vehicle_params.gravity_m_s2, starts[i], origins[i],
                                float(yaws[i]),
                                self.origin, cfg.boot_ready_s, links, cfg.params,
                                uid=int(rng.integers(1, 2**63 - 1)),
                                signing_key=cfg.signing_key,
                                signing_accept_setup=cfg.signing_accept_setup)
            for link_id, ep in enumerate(eps):      # PX4: link id = MAVLink instance
                ep.signing, ep.link_id = v.signing, link_id
            if cfg.inner_loop == "px4":
                v.thrust_full_n = 4.0 * self.vehicle_params.max_thrust_per_motor_n
            self.vehicles.append(v)
            self.endpoints.append(list(zip(eps, links)))
        self._px4 = cfg.inner_loop == "px4"
        self._param_version = [-1] * cfg.n_vehicles
        self._sync_px4_params()
        self._plant_cmd: list = [None] * cfg.n_vehicles
        self._init_background()
        self._opened = False
        self._warm = False
        self._selector: selectors.BaseSelector | None = None
        # lockstep bookkeeping
        self._ticks_per_period = max(1, int(round(cfg.lockstep_period_s / cfg.tick_s)))
        self._tick_count = 0
        self._sp_count_at_boundary = [0] * cfg.n_vehicles
        self.lockstep_timeouts = 0
        # (wall perf_counter [s], simulated time [s]) of each accepted setpoint's arrival,
        # per vehicle (opt-in, for the setpoint rate/jitter bench)
        self.setpoint_arrivals: list[list[tuple[float, float]]] | None = (
            [[] for _ in range(cfg.n_vehicles)] if cfg.record_setpoint_arrivals else None)
        self.wall_start_s = 0.0
        self.ticks_behind = 0
        # fault injection (sim_bridge.faultproxy): vehicle i is silent (sends nothing, drops
        # what arrives) until simulated time _silent_until[i], then its time_boot_ms restarts
        self._silent_until = [-math.inf] * cfg.n_vehicles
        self.reboots: list[tuple[float, int]] = []          # (simulated time, vehicle index)
        self._control: socket.socket | None = None
        self.control_stats: Counter = Counter()
        self._lock = threading.Lock()
        self._update_states()

    # --- lifecycle --------------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        """Simulated time [s] (time_boot_ms / 1000 on the wire)."""
        return self.fleet.t_s

    def open(self) -> None:
        """Bind all sockets (no thread)."""
        if self._opened:
            return
        if not self._warm:
            # Compile (or load) every plant kernel before a client can see us: a first call
            # in the loop would freeze simulated time for seconds on a fresh machine.
            from sim_bridge.kernels import warm_up_fleet

            warm_up_fleet(self.fleet)
            self._warm = True
        self._selector = selectors.DefaultSelector()
        try:
            for eps in self.endpoints:
                for ep, _link in eps:
                    ep.open()
                    self._selector.register(ep.fileno(), selectors.EVENT_READ)
            if self.config.control_port is not None:
                c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self._control = c
                c.bind(("127.0.0.1", self.config.control_port))    # never beyond this host
                c.setblocking(False)
                self._selector.register(c.fileno(), selectors.EVENT_READ)
        except OSError:
            self.close()
            raise
        self._opened = True

    def close(self) -> None:
        """Close every vehicle's endpoints, the control socket and the selector (idempotent)."""
        for eps in self.endpoints:
            for ep, _ in eps:
                ep.close()
        if self._control is not None:
            self._control.close()
            self._control = None
        if self._selector is not None:
            self._selector.close()
            self._selector = None
        self._opened = False

    def _run_loop(self, stop: threading.Event) -> None:
        self.run(stop_event=stop)

    # --- main loop --------------------------------------------------------------------------

    def run(self, duration_s: float | None = None,
            stop_event: threading.Event | None = None) -> None:
        """Run the loop in the calling thread until ``duration_s`` or ``stop_event``.

        ``duration_s`` is simulated time; the loop also ends as soon as ``stop_event`` is set.
        """
        self.open()
        cfg = self.config
        t_end = None if duration_s is None else self.t_s + duration_s
        self.wall_start_s = time.perf_counter()
        anchor_wall, anchor_sim, pace = self.wall_start_s, self.t_s, None
        stop = stop_event or threading.Event()
        while not stop.is_set():
            if t_end is not None and self.t_s >= t_end - 1e-9:
                break
            self._receive()
            new_pace = cfg.speed
            if cfg.lockstep:
                if self._tick_count % self._ticks_per_period == 0:
                    self._lockstep_wait(stop)
                if not cfg.lockstep_strict and \
                        not any(self._streaming(i) for i in range(len(self.vehicles))):
                    # Nobody to wait for: do not race ahead of clients that are starting up.
                    new_pace = min(cfg.speed, cfg.lockstep_idle_speed)
            if new_pace != pace:
                anchor_wall, anchor_sim, pace = time.perf_counter(), self.t_s, new_pace
            with self._lock:
                self.tick()
            if math.isfinite(pace):
                target = anchor_wall + (self.t_s - anchor_sim) / pace
                while True:
                    now = time.perf_counter()
                    if now >= target:
                        if now - target > MAX_CATCH_UP_WALL_S:
                            # Too late to catch up: simulated time stood still meanwhile (as
                            # a slow simulator's does), instead of a burst of simulated
                            # seconds that no client could have answered.
                            self.ticks_behind += 1
                            anchor_wall, anchor_sim = now, self.t_s
                        break
                    self._wait_readable(min(target - now, 0.05))
                    self._receive()

    def _streaming(self, i: int) -> bool:
        return self.vehicles[i].commander.offboard_signal_ok(self.t_s)

    def _wait_readable(self, timeout_s: float) -> None:
        sel = self._selector
        if sel is not None and timeout_s > 0:
            sel.select(timeout_s)

    # --- fault injection ------------------------------------------------------------------------

    def reboot_vehicle(self, i: int, silent_s: float = 0.5) -> None:
        """Inject a fault: vehicle ``i`` goes silent for ``silent_s``, then reports a new boot.

        ``silent_s`` is simulated time; after it the vehicle reports time since a new boot
        (time_boot_ms from 0).  Only the MAVLink side restarts: the vehicle keeps flying (armed,
        same mode and stream rates) -- a flight controller that really reboots in the air stops
        its motors, which no companion can recover.
        """
        if not 0 <= i < len(self.vehicles) or not (math.isfinite(silent_s) and silent_s >= 0):
            raise ValueError(f"reboot_vehicle: no vehicle {i} or bad silent_s {silent_s!r}")
        t = self.t_s
        self._silent_until[i] = t + silent_s
        self.vehicles[i].boot_offset_s = t + silent_s
        self.vehicles[i]._snapshot = None
        self.reboots.append((t, i))
        log.info("vehicle %d: rebooting (silent %.2f s)", i, silent_s)

    def _silent(self, i: int) -> bool:
        return self.t_s < self._silent_until[i]

    def _serve_control(self) -> None:
        """Serve the control datagrams (``--control-port``, 127.0.0.1 only).

        Each is JSON ``{"reboot": i, "silent_s": s}``.  Bad ones are counted and ignored.
        """
        c = self._control
        while c is not None:
            try:
                data, _ = c.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            try:
                req = json.loads(data)
                self.reboot_vehicle(int(req["reboot"]), float(req.get("silent_s", 0.5)))
                self.control_stats["reboot"] += 1
            except (ValueError, TypeError, KeyError, OverflowError):
                self.control_stats["bad_request"] += 1

    def _receive(self) -> None:
        """Handle every pending datagram; replies (ACKs, PARAM_VALUE, ...) go out at once."""
        if self._control is not None:
            self._serve_control()
        arrivals = self.setpoint_arrivals
        for i, (v, eps) in enumerate(zip(self.vehicles, self.endpoints)):
            got = False
            silent = self._silent(i)
            for ep, link in eps:
                msgs = ep.poll()
                if silent:
                    v.stats["rx_dropped_rebooting"] += len(msgs)
                    continue
                if msgs and arrivals is not None:
                    t_wall = time.perf_counter()
                    n_before = v.stats["setpoints_accepted"]
                for msg in msgs:
                    got = True
                    try:
                        v.handle(msg, link)
                    except Exception:                   # noqa: BLE001 - never kills the loop
                        v.stats["rx_handler_error"] += 1
                        log.exception("handler error on %s", ep.name)
                if msgs and arrivals is not None:
                    arrivals[i].extend([(t_wall, self.t_s)]
                                       * (v.stats["setpoints_accepted"] - n_before))
            if got:
                self._flush(eps)

    @staticmethod
    def _flush(eps) -> None:
        for ep, link in eps:
            if link.outbox:
                box = link.outbox
                link.outbox = []
                ep.send_many(box)

    def _period_served(self, i: int, t_ms: int) -> bool:
        """Tell whether vehicle i got its setpoint for the control period starting at ``t_ms``.

        A client that stamps SET_ATTITUDE_TARGET.time_boot_ms with the vehicle time of the
        telemetry it answers (the lockstep contract) releases the period with a stamp >= t_ms;
        stale answers do not.  A client with its own clock in that field (e.g. MAVSDK, whose
        stamps are far from vehicle time) releases it with any new setpoint.  A vehicle without
        a live offboard stream is not waited for.
        """
        c = self.vehicles[i].commander
        sp = c.last_offboard
        if self.config.lockstep_strict:
            if t_ms <= 0:
                return True             # t = 0: the client has not heard from us yet
            if sp is None:
                return False
        elif sp is None or not c.offboard_signal_ok(self.t_s):
            return True
        if abs(sp.stamp_ms - t_ms) <= 2000:
            return sp.stamp_ms >= t_ms
        return self.vehicles[i].stats["setpoints_accepted"] > self._sp_count_at_boundary[i]

    def _lockstep_wait(self, stop: threading.Event) -> None:
        t_ms = int(self.t_s * 1000.0 + 1e-6)
        waiting = [i for i in range(len(self.vehicles)) if not self._period_served(i, t_ms)]
        if waiting:
            timeout = self.config.lockstep_timeout_s
            if self.config.lockstep_strict and any(
                    self.vehicles[i].commander.last_offboard is None for i in waiting):
                timeout = max(timeout, self.config.lockstep_start_timeout_s)
            deadline = time.perf_counter() + timeout
            while waiting and not stop.is_set():
                now = time.perf_counter()
                if now >= deadline:
                    self.lockstep_timeouts += 1
                    break
                self._wait_readable(min(deadline - now, 0.01))
                self._receive()
                waiting = [i for i in waiting if not self._period_served(i, t_ms)]
        self._sp_count_at_boundary = [v.stats["setpoints_accepted"] for v in self.vehicles]

    def _sync_px4_params(self) -> None:
        """``px4`` inner loop: hand each vehicle's changed PX4 parameters to the plant."""
        if not self._px4:
            return
        for i, v in enumerate(self.vehicles):
            if v.params.version != self._param_version[i]:
                self.fleet.set_px4_params(i, v.params.f)
                self._param_version[i] = v.params.version

    def tick(self) -> None:
        """One autopilot tick for every vehicle (no I/O besides sending telemetry)."""
        fleet = self.fleet
        self._sync_px4_params()
        t_s = self.t_s
        for i, v in enumerate(self.vehicles):
            cmd = v.commander.update(t_s, v.kin)
            self._apply(i, v, cmd)
        fleet.step(self._steps_per_tick)
        self._tick_count += 1
        self._update_states()
        t_s = self.t_s
        dt = self.config.tick_s
        for i, (v, eps) in enumerate(zip(self.vehicles, self.endpoints)):
            if self._silent(i):
                for _, link in eps:
                    link.outbox.clear()
                continue
            v.emit_telemetry(t_s, dt)
            self._flush(eps)

    def _apply(self, i: int, v: EmulatedVehicle, cmd) -> None:
        k = self.config.setpoint_delay_ticks
        if k:
            cmd = self._delay(i, v, cmd, k)
        fleet = self.fleet
        if cmd.mode is PlantMode.RATES:
            if self._px4:        # the px4 rate loop tracks body rates (FLU) directly
                fleet.set_setpoint(i, cmd.thrust_n, np.asarray(cmd.vec), RATES)
            else:
                # The plant's RATES mode tracks Euler rates; PX4 rates are body rates (FLU).
                rates = frames.body_rates_to_euler_rates(v.kin.euler_rad, np.asarray(cmd.vec))
                fleet.set_setpoint(i, cmd.thrust_n, rates, RATES)
        elif cmd is not self._plant_cmd[i]:
            if cmd.mode is PlantMode.DISARMED:
                fleet.set_setpoint(i, 0.0, np.zeros(3), DISARMED)
            else:
                fleet.set_setpoint(i, cmd.thrust_n, np.asarray(cmd.vec), ATTITUDE)
        self._plant_cmd[i] = cmd

    def _delay(self, i: int, v: EmulatedVehicle, cmd, k: int):
        """``cmd`` of ``k`` ticks ago while in offboard (the first one held until then).

        Only offboard setpoints travel the link; PX4's own modes (take-off, land, hold) and
        disarming act at once, and restart the queue.
        """
        q = self._delayed[i]
        if v.commander.nav is not NavState.OFFBOARD or cmd.mode is PlantMode.DISARMED:
            q.clear()
            return cmd
        q.append(cmd)
        if len(q) > k + 1:
            q.popleft()
        return q[0]

    def _update_states(self) -> None:
        states = self.fleet.estimates      # telemetry reports the estimate, as PX4 does
        t_s = self.t_s
        fleet = self.fleet
        for i, v in enumerate(self.vehicles):
            v.set_state(t_s, states[i], (lambda k=i: fleet.accel_enu_m_s2(k)))

    # --- reporting --------------------------------------------------------------------------

    def stats(self) -> dict[str, dict[str, int]]:
        """Per-vehicle counters (rx/tx per reason, setpoints, commands) merged over links."""
        out = {}
        for v, eps in zip(self.vehicles, self.endpoints):
            c = Counter(v.stats)
            for ep, _ in eps:
                for k, n in ep.stats.items():
                    c[f"{ep.name.split('/')[-1]}.{k}"] += n
            out[f"sysid{v.sysid}"] = dict(c)
        return out

    def plant_report(self) -> dict:
        """Report what the plant flies beyond the wire: physics mass, motors, wind, estimate, delay.

        For a caller that set these (``companion campaign --sitl``) to check they arrived.
        """
        f, cfg = self.fleet, self.config
        est = _estimator(cfg)
        table = f._wind_table              # (0, 6) for an analytic model
        return {"mass_kg": f.params.mass_kg, "autopilot_mass_kg": self.vehicle_params.mass_kg,
                "motor_efficiency": np.asarray(f._motor_eff).tolist(),
                "wind": getattr(f.wind, "name", type(f.wind).__name__),
                "wind_table_rows": int(table.shape[0]),
                "wind_force_rms_n": float(np.sqrt(np.mean(np.sum(table[:, 0:3] ** 2, axis=1))))
                if table.shape[0] else 0.0,
                "estimator": est.kind, "estimator_seed": est.seed,
                "estimator_pos_slow_std_m": list(est.pos_slow_std),
                "setpoint_delay_ticks": cfg.setpoint_delay_ticks, "tick_s": cfg.tick_s}

    def control_port(self) -> int | None:
        """Bound control port (``config.control_port`` 0: a free one), after ``open``."""
        return self._control.getsockname()[1] if self._control is not None else None

    def payload_records(self) -> dict[str, list[dict]]:
        """Return every DO_SET_ACTUATOR / DO_SET_SERVO received, per vehicle.

        Each entry holds plant time, params, arm state and MAV_RESULT; see
        ``sim_bridge.autopilot.payload``.
        """
        return {f"sysid{v.sysid}": list(v.payload.records) for v in self.vehicles}

    def ports(self) -> list[dict[str, int]]:
        """Bound/target ports per vehicle (after ``open``)."""
        return [{ep.name.split('/')[-1] + "_local": ep.local_port for ep, _ in eps}
                | {ep.name.split('/')[-1] + "_remote": ep.remote[1] for ep, _ in eps}
                for eps in self.endpoints]
