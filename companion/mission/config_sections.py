"""Mission sections of the flight settings.

They are ``guidance``, ``control`` (with the AIFTSMC gains), ``autopilot``, ``wind``,
``timing``, ``safety``, ``sim``, ``spray`` and ``transport``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from companion.errors import MissionError
from companion.mission.convert import (
    ANY,
    NONNEG,
    POS,
    Conv,
    Section,
    boolean,
    choice,
    fail,
    field_defaults,
    integer,
    num,
    optional,
    per_axis,
    read_fields,
    read_flat_section,
    text,
    vector,
)
from companion.mission.schema import (
    ADAPTIVE_MODES,
    INNER_LOOPS,
    LAWS,
    LINK_LOSS_ACTIONS,
    SIG_MODES,
    SIGN_MODES,
    SPRAY_COMMAND_KEYS,
    SPRAY_COMMANDS,
    WIND_MODEL_KEYS,
    WIND_MODELS,
    AutopilotConfig,
    ControlConfig,
    GuidanceConfig,
    SafetyConfig,
    SimConfig,
    SlidingModeGains,
    SprayConfig,
    TimingConfig,
    TransportConfig,
    WindConfig,
)

# Table I gains; lambda and the non-paper values are those of PositionSmcParams and
# InnerLoopConfig (docs/notes/formation.md, docs/notes/dynamics.md, docs/notes/mission.md).
_POSITION_DEFAULTS: dict[str, Any] = {
    "c1": 1.0, "c2": 2.031, "c3": 0.051, "alpha": 0.25, "rho1": 1.2, "rho2": 3.0,
    "lambda": 0.5, "k1_init": 2.0, "k2_init": 0.5,
    "sig_mode": "smooth", "sig_eps": 0.02, "sign_mode": "tanh", "sign_eps": 0.02,
    "adaptive": "bounded", "leak_per_s": 0.05, "k1_max": 8.0, "k2_max": 5.0,
    "adapt_dead_zone_m_s": 0.0,
}
_ATTITUDE_DEFAULTS: dict[str, Any] = {
    "c1": 1.5, "c2": 12.0, "c3": 0.2, "alpha": 0.2, "rho1": 2.0, "rho2": 4.0,
    "lambda": 0.8, "k1_init": 15.0, "k2_init": 5.0,
    "sig_mode": "smooth", "sig_eps": 0.005, "sign_mode": "tanh", "sign_eps": 0.01,
    "adaptive": "bounded", "leak_per_s": 0.1, "k1_max": 40.0, "k2_max": 20.0,
}


def read_guidance(value: Any, path: str) -> GuidanceConfig:
    """Read the ``guidance`` section at ``path`` (absent: the defaults)."""
    s = Section({} if value is None else value, path)
    g = GuidanceConfig(**read_fields(s, GuidanceConfig, {
        "k_attraction": POS,
        "k_repulsion": POS,
        "cruise_speed_m_s": num(gt=0.0, le=15.0),
        "vertical_speed_m_s": num(gt=0.0, le=5.0),
        "max_accel_m_s2": num(gt=0.0, le=10.0),
        "max_jerk_m_s3": num(gt=0.0, le=100.0),
        "vortex_gain": num(ge=0.0, le=10.0),
        "max_repulsive_accel_m_s2": num(gt=0.0, le=50.0),
        "deflection_damping_ratio": num(gt=0.0, le=5.0),
        "max_deflection_accel_m_s2": num(gt=0.0, le=10.0),
        "max_deflection_speed_m_s": num(gt=0.0, le=15.0),
        "vortex_lookahead_s": num(ge=0.0, le=10.0),
        "planning_margin_m": num(ge=0.0, le=10.0),
        "prediction_s": num(ge=0.0, le=10.0),
        "lane_heading_deg": optional(num(gt=-360.0, le=360.0)),
        "edge_overlap_m": num(ge=0.0, le=10.0),
        "end_overshoot_m": num(ge=0.0, le=10.0),
        "join_height_m": num(ge=0.0, le=50.0),
        "join_duration_s": num(gt=0.0, le=60.0),
        "separation_activation_m": num(ge=0.0, le=10.0),
        "separation_gain_per_m": num(ge=0.0, le=100.0),
        "separation_max_m": num(ge=0.0, le=5.0),
    }))
    s.close()
    return g


def read_gains(value: Any, path: str, defaults: Mapping[str, Any]) -> SlidingModeGains:
    """Read one AIFTSMC gain block (``control.position`` or ``control.attitude``) at ``path``.

    Absent keys take ``defaults``; lambda must be < 1 unless ``allow_paper_lambda`` is set.
    """
    s = Section({} if value is None else value, path)
    d = defaults
    pos3 = per_axis(POS)
    allow_big_lambda = s.get("allow_paper_lambda", boolean, False)
    def lam_elem(value: Any, p: str) -> float:
        v = num(gt=0.0, le=2.0)(value, p)
        if v >= 1.0 and not allow_big_lambda:
            raise fail(p, "must be < 1: finite-time convergence needs 0 < lambda < 1 "
                           "(Table I's 1.2 is outside it; set allow_paper_lambda: true in this "
                           "block to fly it anyway)", value)
        return v

    lam = s.get("lambda", per_axis(lam_elem), (d["lambda"],) * 3)
    kwargs = dict(
        c1=s.get("c1", pos3, pos3(d["c1"], "")),
        c2=s.get("c2", pos3, pos3(d["c2"], "")),
        c3=s.get("c3", pos3, pos3(d["c3"], "")),
        alpha=s.get("alpha", per_axis(num(gt=0.0, lt=1.0)), pos3(d["alpha"], "")),
        rho1=s.get("rho1", per_axis(NONNEG), pos3(d["rho1"], "")),
        rho2=s.get("rho2", per_axis(NONNEG), pos3(d["rho2"], "")),
        lambda_=lam,
        k1_init=s.get("k1_init", per_axis(NONNEG), pos3(d["k1_init"], "")),
        k2_init=s.get("k2_init", per_axis(NONNEG), pos3(d["k2_init"], "")),
        sig_mode=s.get("sig_mode", choice(SIG_MODES), d["sig_mode"]),
        sig_eps=s.get("sig_eps", POS, d["sig_eps"]),
        sign_mode=s.get("sign_mode", choice(SIGN_MODES), d["sign_mode"]),
        sign_eps=s.get("sign_eps", POS, d["sign_eps"]),
        adaptive=s.get("adaptive", choice(ADAPTIVE_MODES), d["adaptive"]),
        leak_per_s=s.get("leak_per_s", NONNEG, d["leak_per_s"]),
        k1_max=s.get("k1_max", POS, d["k1_max"]),
        k2_max=s.get("k2_max", POS, d["k2_max"]),
    )
    if "adapt_dead_zone_m_s" in d:              # the position law only
        kwargs["adapt_dead_zone_m_s"] = s.get("adapt_dead_zone_m_s", num(ge=0.0, le=5.0),
                                              d["adapt_dead_zone_m_s"])
    s.close()
    if kwargs["adaptive"] == "bounded":
        for key, kmax in (("k1_init", "k1_max"), ("k2_init", "k2_max")):
            if max(kwargs[key]) > kwargs[kmax]:
                raise fail(s.sub(key), f"must be <= {kmax} ({kwargs[kmax]:g}) with "
                                        "adaptive: bounded", list(kwargs[key]))
    return SlidingModeGains(**kwargs)


def _yaw_or_boot(value: Any, path: str) -> float | None:
    """control.yaw_deg: a number [deg; ENU] or ``boot`` (hold each vehicle's boot heading)."""
    if value is None or value == "boot":
        return None
    return num(gt=-360.0, le=360.0)(value, path)


def read_control(value: Any, path: str) -> ControlConfig:
    """Read the ``control`` section at ``path``: rate, both gain blocks, tilt and yaw settings."""
    s = Section({} if value is None else value, path)
    rate_hz = s.get("rate_hz", num(ge=10.0, le=1000.0), field_defaults(ControlConfig)["rate_hz"])
    position = read_gains(s.raw("position", None), s.sub("position"), _POSITION_DEFAULTS)
    attitude = read_gains(s.raw("attitude", None), s.sub("attitude"), _ATTITUDE_DEFAULTS)
    c = ControlConfig(rate_hz=rate_hz, position=position, attitude=attitude,
                      **read_fields(s, ControlConfig, {
                          "max_tilt_deg": num(gt=0.0, le=60.0),
                          "yaw_deg": _yaw_or_boot,
                          "yaw_slew_rate_deg_s": num(gt=0.0, le=360.0),
                          "max_heading_error_deg": num(gt=0.0, le=180.0),
                          "max_thrust_fraction": num(gt=0.0, le=1.0),
                          "min_thrust_fraction": num(ge=0.0, lt=1.0),
                          "velocity_blend_omega_rad_s": num(ge=0.0, le=50.0),
                          "law": choice(LAWS),
                      }))
    s.close()
    if c.min_thrust_fraction >= c.max_thrust_fraction:
        raise fail(s.sub("min_thrust_fraction"),
                   f"must be < max_thrust_fraction ({c.max_thrust_fraction:g})",
                   c.min_thrust_fraction)
    att = c.attitude
    if (att.sig_mode == "smooth") != (att.sign_mode == "tanh"):
        raise fail(s.sub("attitude.sign_mode"),
                   "the attitude inner loop smooths both terms or neither: use sig_mode: "
                   "smooth with sign_mode: tanh, or literal with literal", att.sign_mode)
    return c


def read_autopilot(value: Any, path: str) -> AutopilotConfig:
    """Read the ``autopilot`` section at ``path``: inner loop, physics rate, hover thrust."""
    return read_flat_section(value, path, AutopilotConfig, {
        "inner_loop": choice(INNER_LOOPS),
        "physics_rate_hz": num(ge=100.0, le=20000.0),
        "hover_thrust": optional(num(gt=0.0, lt=1.0)),
        "command_filter_omega_rad_s": num(gt=0.0, le=1000.0),
        "estimator": choice(("auto", "ekf", "ideal")),
    })


def read_wind(value: Any, path: str) -> WindConfig:
    """Read the ``wind`` section at ``path``; only the selected model's keys are allowed."""
    s = Section({"model": "none"} if value is None else value, path)
    model = s.get("model", choice(WIND_MODELS))
    allowed = WIND_MODEL_KEYS[model]
    vec = vector(3, ANY)
    nonneg3 = vector(3, NONNEG)
    # defaults (WindConfig) = those of the sim_bridge.dynamics.wind builders
    convs: dict[str, Conv] = {
        "force_scale": vector(3, num(ge=0.0, le=10.0)),
        "torque_scale": vector(3, num(ge=0.0, le=10.0)),
        "force_enu_n": vec,
        "torque_body_n_m": vec,
        "mean_force_enu_n": vec,
        "force_amplitude_n": nonneg3,
        "torque_amplitude_n_m": nonneg3,
        "mean_interval_s": POS,
        "duration_s": vector(2, POS),
        "sigma_force_n": nonneg3,
        "sigma_torque_n_m": nonneg3,
        "correlation_time_s": POS,
        "horizon_s": num(gt=0.0, le=86400.0),
        "table_dt_s": num(gt=0.0, le=1.0),
        "seed": integer(ge=0),
    }
    vals = read_fields(s, WindConfig, {k: c for k, c in convs.items() if k in allowed})
    s.close(allowed_note=f" for wind model '{model}'")
    if "duration_s" in allowed and vals["duration_s"][0] > vals["duration_s"][1]:
        raise fail(s.sub("duration_s"), "must be [min_s, max_s] with min_s <= max_s",
                   list(vals["duration_s"]))
    return WindConfig(model=model, **vals)


def read_timing(value: Any, path: str) -> TimingConfig:
    """Read the ``timing`` section at ``path`` (the removed ``hover_before_landing_s`` fails)."""
    return read_flat_section(value, path, TimingConfig, {
        "hover_after_takeoff_s": num(ge=0.0, le=600.0),
        "transient_s": num(ge=0.0, le=600.0),
        "land_timeout_s": num(gt=0.0, le=3600.0),
    }, removed={"hover_before_landing_s": "this key was removed: it never held the vehicles "
                "(the descent starts at the end of the last lane); delete it from the file"})


def read_safety(value: Any, path: str) -> SafetyConfig:
    """Read the ``safety`` section at ``path``: separations, tilt, geofence, link loss."""
    return read_flat_section(value, path, SafetyConfig, {
        "min_separation_m": num(gt=0.0, le=100.0),
        "min_obstacle_clearance_m": num(ge=0.0, le=100.0),
        "max_tilt_deg": num(gt=0.0, lt=90.0),
        "geofence_margin_m": num(ge=0.0, le=1000.0),
        "max_altitude_m": num(gt=0.0, le=500.0),
        "link_loss_action": choice(LINK_LOSS_ACTIONS),
        "link_timeout_s": num(gt=0.0, le=60.0),
    })


def read_sim(value: Any, path: str) -> SimConfig:
    """Read the ``sim`` section at ``path``: duration limit [s] and seed."""
    return read_flat_section(value, path, SimConfig, {
        "duration_limit_s": num(gt=0.0, le=86400.0),
        "seed": integer(ge=0),
    })


def _signing_key_path(base_dir: Path | None) -> Conv:
    """Return a converter of a signing key file path (relative to the mission file).

    The file is checked like ``companion fly`` reads it: present, owner-only, 32 bytes.  The key
    is not kept.
    """
    def conv(value: Any, path: str) -> str:
        from companion.transport.signing import SigningKeyError, load_signing_key

        raw = text()(value, path)
        try:
            p = Path(raw).expanduser()
        except RuntimeError:                 # ~user of an unknown user
            raise fail(path, "the home directory in the path is unknown", value) from None
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        try:
            load_signing_key(p)
        except SigningKeyError as exc:
            raise MissionError(path, exc.problem + f" ({p})") from None
        return str(p)

    return conv


def read_spray(value: Any, path: str) -> SprayConfig | None:
    """Read the ``spray`` section at ``path`` (None if absent: no spray commands are sent)."""
    if value is None:
        return None
    s = Section(value, path)
    command = s.get("command", choice(SPRAY_COMMANDS), field_defaults(SprayConfig)["command"])
    allowed = SPRAY_COMMAND_KEYS[command]
    unit = num(ge=-1.0, le=1.0)
    pwm = num(ge=500.0, le=2500.0)
    convs: dict[str, Conv] = {
        "actuator": integer(ge=1, le=6), "actuator_set": integer(ge=0, le=255),
        "on_value": unit, "off_value": unit,
        "servo_instance": integer(ge=1, le=255),
        "on_pwm_us": pwm, "off_pwm_us": pwm,
    }
    vals = read_fields(s, SprayConfig, {k: c for k, c in convs.items() if k in allowed})
    c = SprayConfig(command=command, **vals, **read_fields(s, SprayConfig, {
        "min_ground_speed_m_s": num(ge=0.0, le=20.0),
        "detour_off_m": num(gt=0.0, le=10.0),
    }))
    s.close(allowed_note=f" for spray command '{command}'")
    on_off = (c.on_value, c.off_value) if command == "do_set_actuator" else (c.on_pwm_us,
                                                                           c.off_pwm_us)
    if on_off[0] == on_off[1]:
        key = "off_value" if command == "do_set_actuator" else "off_pwm_us"
        raise fail(s.sub(key), "must differ from the on value (the boom would never switch)",
                   on_off[1])
    return c


def read_transport(value: Any, path: str, base_dir: Path | None = None) -> TransportConfig:
    """Read the ``transport`` section at ``path``; the key file resolves against ``base_dir``."""
    return read_flat_section(value, path, TransportConfig, {
        "setpoint_rate_hz": num(ge=5.0, le=250.0),
        "heartbeat_rate_hz": num(ge=0.2, le=10.0),
        "command_ack_timeout_s": num(gt=0.0, le=30.0),
        "command_retries": integer(ge=0, le=20),
        "configure_streams": boolean,
        "signing_key_file": _signing_key_path(base_dir),
    })
