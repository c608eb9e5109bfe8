"""Metrics on synthetic logs with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.obstacle import Obstacle
from companion.report.info import MissionInfo
from companion.report.log import TickLog
from companion.report.metrics import (
    Thresholds,
    check_requirements,
    compare_runs,
    compute_metrics,
    coverage_raster,
)

from _report_fixtures import _info, _synthetic  # noqa: E402  (tests/companion on sys.path)


@pytest.fixture(scope="module")
def metrics():
    return compute_metrics(_synthetic(), _info())


def test_that_constant_formation_error_gives_that_rms_and_never_settles(metrics):
    st = metrics.formation["uav2"]["x"]
    assert st.rms_m == pytest.approx(0.1)
    assert st.max_m == pytest.approx(0.1)
    assert st.settling_time_s == math.inf
    assert metrics.formation["uav2"]["y"].rms_m == pytest.approx(0.0, abs=1e-12)  # pos - ref
    assert math.isnan(metrics.formation["uav1"]["x"].rms_m)  # leader: no eq. (11) error


def test_that_decaying_error_settles_at_the_first_tick_inside_the_band(metrics):
    assert metrics.formation["uav3"]["x"].settling_time_s == pytest.approx(1.4)


def test_that_leader_tracking_rms_is_the_norm_of_the_slot_error(metrics):
    assert metrics.leader_tracking_rms_m == pytest.approx(0.05)
    assert metrics.leader_tracking_rms_axis_m["y"] == pytest.approx(0.04)


def test_that_distances_and_clearance_match_the_geometry(metrics):
    assert metrics.t_airborne_s == pytest.approx(1.3)
    assert metrics.min_separation_m == pytest.approx(math.hypot(1.0, 1.5))
    assert set(metrics.min_separation_pair) in ({"uav1", "uav2"}, {"uav1", "uav3"})
    assert metrics.min_obstacle_clearance_m["uav2"] == pytest.approx(1.0)
    assert metrics.min_obstacle_clearance_m["uav1"] == pytest.approx(2.5)


def test_that_tilt_saturation_chattering_and_mission_time_are_measured(metrics):
    assert metrics.max_tilt_rad["uav1"] == pytest.approx(0.1)  # 0.5 rad before take-off ignored
    assert metrics.thrust_saturation_time_s["uav2"] == pytest.approx(1.0)
    assert metrics.thrust_saturation_time_s["uav1"] == 0.0
    assert metrics.chattering_per_s["uav3"]["thrust_cmd_n"] == pytest.approx(2.0)
    assert metrics.chattering_per_s["uav1"]["thrust_cmd_n"] == 0.0
    assert metrics.mission_completed
    assert metrics.mission_time_s == pytest.approx(35.0)
    assert metrics.nan_columns == ()


def test_that_requirements_report_the_failing_follower_axis(metrics):
    # uav2's 0.1 m, recomputed from pos - ref, is 0.1 to rounding: judge it against 0.0999
    checks = {c.name: c for c in check_requirements(metrics,
                                                    Thresholds(max_formation_rms_m=0.0999))}
    assert not checks["formation_rms[uav2.x]"].passed
    assert checks["formation_rms[uav3.x]"].passed
    assert checks["leader_tracking_rms"].passed
    assert checks["max_motor_thrust"].passed  # exactly at T_max is within limits
    assert checks["nan_columns"].passed
    assert checks["min_separation"].passed and checks["obstacle_clearance[uav2]"].passed
    assert not checks["coverage"].passed  # the field is wider than the three swaths


def test_that_a_nan_appearing_mid_run_is_flagged():
    arr = _synthetic()
    arr["pos_enu_y_m"] = arr["pos_enu_y_m"].copy()
    arr["pos_enu_y_m"][np.flatnonzero(arr["vehicle"] == "uav2")[100]] = np.nan
    arr["torque_cmd_x_n_m"][np.flatnonzero(arr["vehicle"] == "uav3")[5]] = 0.0
    m = compute_metrics(arr, _info())
    assert "uav2:pos_enu_y_m" in m.nan_columns and "uav3:torque_cmd_x_n_m" in m.nan_columns
    assert not {c.name: c for c in check_requirements(m)}["nan_columns"].passed


def _straight_pass(x_end: float) -> dict[str, np.ndarray]:
    log = TickLog(["a"])
    for k, x in enumerate(np.arange(-1.0, x_end + 1e-9, 0.07)):
        log.append_tick(k * 0.1, "coverage", pos_enu_m=[[x, 0.5, 2.0]], spraying=1.0)
    return log.to_arrays()


@pytest.mark.parametrize("method", ["report", "guidance"])
def test_that_a_straight_pass_covers_its_swath_capsule(method):
    info = MissionInfo(((0, 0), (10, 0), (10, 1), (0, 1)), (), ("a",), "a", 1.0, 8.0)
    assert coverage_raster(_straight_pass(11.0), info, method=method).fraction == pytest.approx(1.0)
    half = coverage_raster(_straight_pass(5.0), info, method=method).fraction
    assert half == pytest.approx((5.0 + math.pi * 0.25 / 2) / 10.0, abs=0.005)


def test_that_report_and_guidance_rasterizers_agree_on_a_fleet_log():
    arr, info = _synthetic(), _info()
    a = coverage_raster(arr, info, method="report")
    b = coverage_raster(arr, info, method="guidance")
    assert a.fraction == pytest.approx(b.fraction, abs=0.002)
    assert np.array_equal(a.eligible, b.eligible)


@pytest.mark.parametrize("method", ["report", "guidance"])
def test_that_obstacle_footprints_are_not_part_of_the_field(method):
    info = MissionInfo(((0, 0), (10, 0), (10, 1), (0, 1)), (Obstacle((5.0, 0.5), 0.3),),
                       ("a",), "a", 1.0, 8.0)
    r = coverage_raster(_straight_pass(11.0), info, method=method)
    assert r.fraction == pytest.approx(1.0)
    assert r.eligible.sum() == pytest.approx((10.0 - math.pi * 0.09) / r.resolution_m**2, rel=0.01)


def test_that_identical_runs_compare_equal_and_a_slower_run_does_not():
    a = _synthetic()
    same = compare_runs(a, a, _info())
    assert same.passed and all(i.rel_diff == 0.0 for i in same.items)
    slow = compare_runs(a, _synthetic(time_scale=0.8), _info())
    assert not slow.passed
    assert not {i.name: i for i in slow.items}["mission_time_s"].passed


def test_that_metrics_serialise_to_json(metrics):
    import json

    d = json.loads(json.dumps(metrics.to_dict(), allow_nan=False))
    assert d["formation"]["uav2"]["x"]["settling_time_s"] is None
    assert d["min_separation_pair"][0] == "uav1"


def test_that_mission_info_is_built_from_the_field160_mission():
    from pathlib import Path

    from companion.mission import load_mission
    from companion.report.info import mission_info_from_mission

    root = Path(__file__).resolve().parents[2]
    info = mission_info_from_mission(load_mission(root / "missions" / "field160.yaml"))
    assert info.leader_id == "uav1" and info.follower_ids == ("uav2", "uav3")
    assert len(info.obstacles) == 3 and info.max_thrust_per_motor_n > 0
    assert info.receive_weights == {"uav2": {"uav1": 1.0}, "uav3": {"uav2": 1.0}}


def test_that_a_log_without_phases_fails_the_nan_check():
    log = TickLog(["a"])
    for k in range(3):
        blk = log.new_tick(0.1 * k)
        blk[:, 3:6] = 1.0
    arr = log.to_arrays()
    assert list(arr["phase"]) == ["unset"] * 3
    from companion.report.metrics import nan_check

    assert "a:phase" in nan_check(arr, ("a",))


def test_that_rows_after_the_handover_to_px4_land_are_not_judged_as_control():
    """A drifting on-ground estimate after the companion handed over to PX4's Land mode
    (phase px4_land), or a fleet waiting in PX4's Hold (px4_hold), is not a formation or
    tracking error; the same rows as `landing` are."""
    base = _synthetic()
    rms = {}
    for label in ("landing", "px4_land", "px4_hold"):
        a = {k: np.array(v, copy=True) for k, v in base.items()}
        late = (a["t_s"] >= 32.0) & (a["phase"] != "landed")
        a["phase"] = a["phase"].astype(object)
        a["phase"][late] = label
        a["ref_enu_y_m"][late & (a["vehicle"] == "uav2")] -= 3.0   # uav2 3 m off its slot
        a["ref_enu_x_m"][late & (a["vehicle"] == "uav1")] -= 3.0   # the leader 3 m off
        m = compute_metrics(a, _info())
        rms[label] = (m.formation["uav2"]["y"].rms_m, m.leader_tracking_rms_m)
        assert m.mission_completed
    assert rms["px4_land"][0] == pytest.approx(0.0, abs=1e-12)
    assert rms["px4_land"][1] == pytest.approx(0.05)
    assert rms["px4_hold"] == rms["px4_land"]
    assert rms["landing"][0] > 0.5 and rms["landing"][1] > 0.5


def test_that_the_controllers_own_error_columns_are_not_trusted():
    """The law's logged form_err / slot_err say the formation is perfect; the positions and
    references say otherwise: the metrics go by the latter (docs/metrics.md)."""
    a = {k: np.array(v, copy=True) for k, v in _synthetic().items()}
    for ax in "xyz":
        a[f"form_err_{ax}_m"][a["vehicle"] != "uav1"] = 0.0
        a[f"slot_err_{ax}_m"][:] = 0.0
    m = compute_metrics(a, _info())
    assert m.formation["uav2"]["x"].rms_m == pytest.approx(0.1)
    assert m.formation["uav3"]["x"].settling_time_s == pytest.approx(1.4)
    assert m.slot["uav2"]["x"].rms_m == pytest.approx(0.13)
    assert m.leader_tracking_rms_m == pytest.approx(0.05)
    failed = {c.name for c in check_requirements(m, Thresholds(max_formation_rms_m=0.05))
              if not c.passed}
    assert "formation_rms[uav2.x]" in failed


def test_that_the_formation_error_follows_the_graph_weights():
    """e_i = sum_j w_ij (slot_i - slot_j): doubling uav3's weight on uav2 doubles its error."""
    arr = _synthetic()
    graph = {"uav2": {"uav1": 1.0}, "uav3": {"uav2": 2.0}}
    m = compute_metrics(arr, _info(receive_weights=graph))
    assert m.formation["uav3"]["x"].max_m == pytest.approx(2 * 0.2 * math.exp(-10.0), rel=1e-6)
    # uav3 hearing the leader instead: its slot error minus the leader's
    m = compute_metrics(arr, _info(receive_weights={"uav2": {"uav1": 1.0},
                                                     "uav3": {"uav1": 1.0}}))
    assert m.formation["uav3"]["x"].rms_m > 0.1


def test_that_neighbours_on_their_own_ticks_are_interpolated():
    """Logs whose vehicles have ticks of their own: uav2's rows half a tick late (its
    position and reference moved with them) give the same eq. (11) error."""
    a = {k: np.array(v, copy=True) for k, v in _synthetic().items()}
    two = a["vehicle"] == "uav2"
    a["t_s"][two] += 0.05
    a["pos_enu_x_m"][two] += 0.05          # uav2 moves at 1 m/s along x
    a["ref_enu_x_m"][two] += 0.05
    m = compute_metrics(a, _info())
    assert m.formation["uav2"]["x"].rms_m == pytest.approx(0.1, abs=1e-9)
    assert m.formation["uav2"]["y"].max_m == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("graph, what", [
    ({"uav2": {"uav1": 1.0}}, "uav3"),
    ({"uav2": {"uav1": 1.0}, "uav3": {"uav9": 1.0}}, "uav9"),
    ({"uav2": {"uav1": 1.0}, "uav3": {"uav2": 0.0}}, "weight"),
])
def test_that_a_bad_graph_is_refused_by_name(graph, what):
    with pytest.raises(ValueError, match=what):
        _info(receive_weights=graph)
