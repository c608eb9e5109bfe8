"""Mission schema v1: field160 loads with the paper's values; every bad input fails with
a MissionError whose message starts with the YAML key path and says what is wrong."""

from __future__ import annotations

import copy
import dataclasses
import math
import pickle
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from companion.errors import CompanionError, MissionError
from companion.mission import Mission, geometry, load_mission, mission_from_dict
from companion.mission.load import _TOP_KEYS

ROOT = Path(__file__).resolve().parents[2]
FIELD160 = ROOT / "missions" / "field160.yaml"
ALL_MISSIONS = sorted((ROOT / "missions").rglob("*.yaml"))


@pytest.fixture(scope="module")
def raw160() -> dict:
    return yaml.safe_load(FIELD160.read_text())


def _fails(data: dict, path: str, *fragments: str) -> MissionError:
    with pytest.raises(MissionError) as info:
        mission_from_dict(data)
    err = info.value
    assert err.path == path, str(err)
    assert str(err).startswith(f"{path}: "), str(err)
    for frag in fragments:
        assert frag in str(err), str(err)
    return err


# ----------------------------------------------------------------------------- field160
def test_that_field160_loads_with_the_paper_values():
    m = load_mission(FIELD160)
    assert isinstance(m, Mission)
    assert m.schema_version == 1 and m.name == "field160"
    assert m.field.area_m2 == pytest.approx(160.0)
    vm = m.vehicle_model
    assert (vm.mass_kg, vm.inertia_kg_m2, vm.arm_length_m, vm.gravity_m_s2) == (
        1.6, (0.0232, 0.0249, 0.0342), 0.2, 9.8)
    assert vm.max_thrust_per_motor_n == 8.0
    starts = {v.id: v.start_enu_m for v in m.vehicles}
    assert starts == {"uav1": (0.5, 0.5, 0.01), "uav2": (-1.0, -2.0, 0.01),
                      "uav3": (-1.0, 2.0, 0.01)}
    assert m.leader.id == "uav1"
    assert [v.mavlink.system_id for v in m.vehicles] == [1, 2, 3]
    assert all(v.origin_enu_m == v.start_enu_m and v.origin_from_start for v in m.vehicles)
    assert m.formation.offsets_dict() == {"uav1": (0.0, 0.0, 0.0), "uav2": (0.0, -1.0, 0.0),
                                          "uav3": (0.0, 1.0, 0.0)}
    # eq. (35): b_2 = 1 (uav2 <- leader), a_32 = 1 (uav3 <- uav2)
    assert [(e.follower_id, e.source_id, e.weight) for e in m.formation.edges] == [
        ("uav2", "uav1", 1.0), ("uav3", "uav2", 1.0)]
    assert [o.id for o in m.obstacles] == ["tree1", "tree2", "tree3"]
    assert (m.guidance.k_attraction, m.guidance.k_repulsion) == (3.0, 0.5)
    p, a = m.control.position, m.control.attitude
    assert (p.c1, p.c2, p.c3, p.alpha, p.rho1, p.rho2) == (
        (1.0,) * 3, (2.031,) * 3, (0.051,) * 3, (0.25,) * 3, (1.2,) * 3, (3.0,) * 3)
    assert (a.c1, a.c2, a.c3, a.alpha, a.rho1, a.rho2) == (
        (1.5,) * 3, (12.0,) * 3, (0.2,) * 3, (0.2,) * 3, (2.0,) * 3, (4.0,) * 3)
    assert p.lambda_ == (0.5,) * 3 and a.lambda_ == (0.8,) * 3   # Table I's 1.2 is not < 1
    assert m.wind.model == "paper"
    assert m.safety.min_separation_m == 0.7 and m.safety.min_obstacle_clearance_m == 0.3
    assert m.field.geodetic_origin.lat_deg == 47.397742
    assert m.source == str(FIELD160)


def test_that_a_mission_is_deeply_immutable():
    m = load_mission(FIELD160)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.name = "x"  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.vehicle_model.mass_kg = 2.0  # type: ignore[misc]

    def no_lists(obj, where="mission"):
        assert not isinstance(obj, (list, dict, set)), where
        if dataclasses.is_dataclass(obj):
            for f in dataclasses.fields(obj):
                no_lists(getattr(obj, f.name), f"{where}.{f.name}")
        elif isinstance(obj, tuple):
            for i, x in enumerate(obj):
                no_lists(x, f"{where}[{i}]")

    no_lists(m)
    hash(m)  # frozen all the way down: hashable


def test_that_the_vehicle_model_builds_quadrotor_params():
    qp = load_mission(FIELD160).vehicle_params()
    assert qp.mass_kg == 1.6 and qp.inertia_kg_m2 == (0.0232, 0.0249, 0.0342)


@pytest.mark.parametrize("path", ALL_MISSIONS, ids=lambda p: p.name)
def test_that_the_wind_block_feeds_wind_from_config(path):
    from sim_bridge.dynamics.wind import wind_from_config

    w = load_mission(path).wind
    model = wind_from_config(w.as_config())
    assert model.name == w.model
    force, torque = model.force_torque(12.3)
    if w.model == "none":
        assert not force.any() and not torque.any()
    elif w.model == "paper":
        assert model.params.tolist() == [*w.force_scale, *w.torque_scale]
        assert np.linalg.norm(force) > 0.0
    else:                                   # tabulated: the mission's seed, horizon and step
        again = wind_from_config({**w.as_config(), "seed": w.seed + 1})
        assert model.params[0] == w.table_dt_s
        assert (model.table.shape[0] - 1) * w.table_dt_s >= w.horizon_s - w.table_dt_s
        assert not np.array_equal(model.table, again.table)


def test_that_a_constant_wind_block_reaches_the_model_unchanged(raw160):
    d = copy.deepcopy(raw160)
    d["wind"] = {"model": "constant", "force_enu_n": [0.5, -0.25, 0.125],
                 "torque_body_n_m": [0.01, 0.0, -0.02]}
    from sim_bridge.dynamics.wind import wind_from_config

    force, torque = wind_from_config(mission_from_dict(d).wind.as_config()).force_torque(3.0)
    assert force.tolist() == [0.5, -0.25, 0.125] and torque.tolist() == [0.01, 0.0, -0.02]


@pytest.mark.parametrize("path", ALL_MISSIONS, ids=lambda p: p.name)
def test_that_every_mission_in_missions_loads(path):
    load_mission(path)


def test_that_the_l_field_is_non_convex_and_loads():
    m = load_mission(ROOT / "missions" / "examples" / "l_field.yaml")
    assert m.field.area_m2 == pytest.approx(256.0)


def test_that_dict_and_file_loading_agree(raw160):
    a = load_mission(copy.deepcopy(raw160))
    b = load_mission(FIELD160)
    assert dataclasses.replace(b, source=None) == a


def test_that_scalar_and_list_gains_are_both_accepted(raw160):
    d = copy.deepcopy(raw160)
    d["control"]["attitude"]["c2"] = [12.0, 12.5, 13]
    d["control"]["attitude"]["c1"] = 2
    m = mission_from_dict(d)
    assert m.control.attitude.c2 == (12.0, 12.5, 13.0)
    assert m.control.attitude.c1 == (2.0, 2.0, 2.0)


def test_that_optional_sections_take_their_defaults(raw160):
    d = copy.deepcopy(raw160)
    for key in ("guidance", "control", "autopilot", "timing", "safety", "sim", "transport",
                "vehicle_model", "description"):
        d.pop(key)
    m = mission_from_dict(d)
    assert m.control.rate_hz == 100.0 and m.transport.setpoint_rate_hz == 100.0
    assert m.control.position.c2 == (2.031,) * 3
    assert m.safety.link_loss_action == "hold"


def test_that_transport_configure_streams_defaults_on_and_reaches_the_lifecycle(raw160):
    from companion.offboard.wiring import runner_config_from_mission
    m = mission_from_dict(copy.deepcopy(raw160))
    assert m.transport.configure_streams is True
    assert runner_config_from_mission(m).lifecycle.configure_streams is True
    d = copy.deepcopy(raw160)
    d.setdefault("transport", {})["configure_streams"] = False
    m = mission_from_dict(d)
    assert m.transport.configure_streams is False
    assert runner_config_from_mission(m).lifecycle.configure_streams is False


# ----------------------------------------------------------------------------- bad inputs
def _set(d: dict, dotted: str, value) -> dict:
    d = copy.deepcopy(d)
    node = d
    parts = dotted.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return d


BAD = [
    # (key to set, value, expected error path, fragments of the message)
    ("colour", "red", "colour", ["unknown key"]),
    ("field.swath_widht_m", 1.0, "field.swath_widht_m", ["unknown key", "swath_width_m"]),
    ("control.position.gain", 1.0, "control.position.gain", ["unknown key"]),
    ("vehicles.1.mavlink.baud", 57600, "vehicles[1].mavlink.baud", ["unknown key"]),
    ("wind.force_enu_n", [1, 0, 0], "wind.force_enu_n", ["unknown key for wind model 'paper'"]),
    ("vehicle_model.mass_kg", "1.6", "vehicle_model.mass_kg", ["must be a number", "'1.6'"]),
    ("vehicle_model.mass_kg", True, "vehicle_model.mass_kg", ["must be a number", "true"]),
    ("vehicle_model.mass_kg", -1.6, "vehicle_model.mass_kg", ["must be > 0 (got -1.6)"]),
    ("vehicle_model.mass_kg", float("nan"), "vehicle_model.mass_kg", ["finite"]),
    ("vehicle_model.inertia_kg_m2", [0.02, 0.02], "vehicle_model.inertia_kg_m2",
     ["exactly 3"]),
    ("vehicle_model.inertia_kg_m2", [0.02, -0.02, 0.03], "vehicle_model.inertia_kg_m2[1]",
     ["must be > 0"]),
    ("vehicles.0.mavlink.system_id", 1.0, "vehicles[0].mavlink.system_id", ["integer"]),
    ("vehicles.0.mavlink.system_id", 256, "vehicles[0].mavlink.system_id", ["<= 255"]),
    ("vehicles.2.mavlink.system_id", 2, "vehicles[2].mavlink.system_id",
     ["duplicate MAVLink system id", "uav2"]),
    ("vehicles.2.id", "uav2", "vehicles[2].id", ["duplicate vehicle id"]),
    ("vehicles.1.role", "leader", "vehicles", ["exactly one", "leader"]),
    ("vehicles.1.role", "wingman", "vehicles[1].role", ["one of leader, follower"]),
    ("vehicles.0.mavlink.url", "udp:14540", "vehicles[0].mavlink.url", ["connection string"]),
    ("vehicles.0.start_enu_m", [0.5, 0.5, -1], "vehicles[0].start_enu_m[2]", ["ground"]),
    ("field.boundary_enu_m", [[0, 0], [10, 10], [10, 0], [0, 10]], "field.boundary_enu_m",
     ["self-intersecting", "edge 0", "edge 2"]),
    ("field.boundary_enu_m", [[0, 0], [1, 1], [2, 2]], "field.boundary_enu_m", ["no area"]),
    ("field.boundary_enu_m", [[0, 0], [1, 1]], "field.boundary_enu_m", ["at least 3"]),
    ("field.lane_overlap_m", 2.0, "field.lane_overlap_m", ["smaller than field.swath_width_m"]),
    ("obstacles.1.center_enu_m", [30.0, 0.0], "obstacles[1].center_enu_m",
     ["tree2", "outside the field"]),
    ("obstacles.2.id", "tree1", "obstacles[2].id", ["duplicate obstacle id"]),
    ("formation.receive_from", {"uav2": {"uav1": 1.0}, "uav3": {}}, "formation.receive_from.uav3",
     ["at least one source"]),
    ("formation.receive_from", {"uav2": {"uav3": 1.0}, "uav3": {"uav2": 1.0}},
     "formation.receive_from.uav2", ["uav2 cannot reach the leader uav1"]),
    ("formation.receive_from", {"uav2": {"uav1": 1.0}}, "formation.receive_from.uav3",
     ["uav3 cannot reach the leader", "receives from no vehicle"]),
    ("formation.receive_from.uav3", {"uav3": 1.0}, "formation.receive_from.uav3.uav3",
     ["self-loop"]),
    ("formation.receive_from.uav3", {"uav9": 1.0}, "formation.receive_from.uav3.uav9",
     ["unknown vehicle id"]),
    ("formation.receive_from.uav3", {"uav2": 0.0}, "formation.receive_from.uav3.uav2",
     ["must be > 0"]),
    ("formation.receive_from.uav1", {"uav2": 1.0}, "formation.receive_from.uav1",
     ["leader"]),
    ("formation.offsets_enu_m.uav3", [0, -1, 0], "formation.offsets_enu_m.uav3",
     ["uav3 and uav2", "same place"]),
    ("formation.offsets_enu_m.uav3", [0, -0.5, 0], "formation.offsets_enu_m.uav3",
     ["closer than safety.min_separation_m"]),
    ("formation.offsets_enu_m.uav1", [1, 0, 0], "formation.offsets_enu_m.uav1", ["[0, 0, 0]"]),
    ("formation.offsets_enu_m.uav7", [0, 3, 0], "formation.offsets_enu_m.uav7",
     ["unknown vehicle id"]),
    ("schema_version", 2, "schema_version", ["unsupported schema version", "(got 2)"]),
    ("control.position.lambda", 1.2, "control.position.lambda", ["< 1", "allow_paper_lambda"]),
    ("control.position.sig_mode", "exact", "control.position.sig_mode", ["smooth, literal"]),
    ("control.position.c2", [2.0, 2.5, 3.0], "control.position.c2",
     ["one value for x, y and z"]),
    ("control.position.k1_init", 9.0, "control.position.k1_init", ["k1_max"]),
    ("control.position.alpha", 1.0, "control.position.alpha", ["< 1"]),
    ("control.attitude.sign_mode", "literal", "control.attitude.sign_mode",
     ["smooths both terms or neither"]),
    ("control.min_thrust_fraction", 0.95, "control.min_thrust_fraction",
     ["max_thrust_fraction"]),
    ("control.rate_hz", 300, "control.rate_hz", ["whole number of physics steps"]),
    ("control.rate_hz", 5, "control.rate_hz", [">= 10"]),
    ("control.max_tilt_deg", 40, "control.max_tilt_deg", ["safety.max_tilt_deg"]),
    ("autopilot.hover_thrust", 1.2, "autopilot.hover_thrust", ["< 1"]),
    ("transport.setpoint_rate_hz", 500, "transport.setpoint_rate_hz", ["<= 250"]),
    ("transport.configure_streams", "yes", "transport.configure_streams", ["true or false"]),
    ("safety.link_loss_action", "rtl", "safety.link_loss_action", ["hold, land"]),
    ("field.working_height_m", 8.0, "field.working_height_m", ["safety.max_altitude_m"]),
    ("vehicles.1.start_enu_m", [-10.0, -2.0, 0.0], "vehicles[1].start_enu_m",
     ["outside the field", "geofence_margin_m"]),
    ("vehicles.1.start_enu_m", [0.6, 0.6, 0.0], "vehicles[1].start_enu_m",
     ["uav2 starts", "from uav1"]),
    ("field", [1, 2], "field", ["must be a mapping"]),
]


@pytest.mark.parametrize("key,value,path,fragments", BAD, ids=[f"{b[0]}={b[1]!r}" for b in BAD])
def test_that_each_bad_input_fails_naming_the_key_path(raw160, key, value, path, fragments):
    _fails(_set(raw160, key, value), path, *fragments)


def test_that_missing_required_keys_are_named(raw160):
    d = copy.deepcopy(raw160)
    del d["field"]["swath_width_m"]
    _fails(d, "field.swath_width_m", "required key is missing")


def test_that_the_paper_lambda_is_accepted_only_when_asked_for(raw160):
    d = _set(raw160, "control.attitude.lambda", 1.2)
    d["control"]["attitude"]["allow_paper_lambda"] = True
    assert mission_from_dict(d).control.attitude.lambda_ == (1.2,) * 3


def test_that_mission_error_is_a_value_error_and_a_companion_error(raw160):
    err = _fails(_set(raw160, "vehicle_model.mass_kg", -1.6), "vehicle_model.mass_kg")
    assert isinstance(err, ValueError) and isinstance(err, CompanionError)
    assert str(err) == "vehicle_model.mass_kg: must be > 0 (got -1.6)"
    again = pickle.loads(pickle.dumps(err))
    assert (again.path, str(again)) == (err.path, str(err))


def test_that_a_yaml_syntax_error_names_the_line(tmp_path):
    bad = tmp_path / "broken.yaml"
    bad.write_text("schema_version: 1\nname: x\nfield:\n  boundary_enu_m: [[0, 0], [1, 0]\n"
                   "  working_height_m: 2\n")
    with pytest.raises(MissionError, match=r"broken\.yaml line \d+, column \d+: invalid YAML"):
        load_mission(bad)


def test_that_a_duplicate_yaml_key_is_rejected_with_its_line(tmp_path):
    text = FIELD160.read_text().replace("name: field160\n", "name: field160\nname: again\n")
    bad = tmp_path / "dup.yaml"
    bad.write_text(text)
    with pytest.raises(MissionError, match=r"line 8, column 1: invalid YAML: duplicate key 'name'"):
        load_mission(bad)


def test_that_exponent_floats_without_a_dot_are_numbers(tmp_path):
    text = FIELD160.read_text().replace("max_thrust_per_motor_n: 8.0",
                                        "max_thrust_per_motor_n: 8e0")
    p = tmp_path / "exp.yaml"
    p.write_text(text)
    assert load_mission(p).vehicle_model.max_thrust_per_motor_n == 8.0


def test_that_missing_and_empty_files_raise_mission_error(tmp_path):
    with pytest.raises(MissionError, match="cannot read mission file"):
        load_mission(tmp_path / "nope.yaml")
    (tmp_path / "empty.yaml").write_text("# nothing\n")
    with pytest.raises(MissionError, match="empty"):
        load_mission(tmp_path / "empty.yaml")


def test_that_the_documented_top_level_keys_are_the_accepted_ones():
    doc = (ROOT / "docs" / "mission-schema.md").read_text()
    for key in _TOP_KEYS:
        assert f"`{key}`" in doc, key


# ----------------------------------------------------------------------------- geometry
def test_that_segment_intersection_handles_crossing_touching_and_disjoint():
    assert geometry.segments_intersect((0, 0), (2, 2), (0, 2), (2, 0))
    assert geometry.segments_intersect((0, 0), (2, 0), (1, 0), (1, 5))        # T-touch
    assert geometry.segments_intersect((0, 0), (2, 0), (1, 0), (3, 0))        # collinear overlap
    assert not geometry.segments_intersect((0, 0), (2, 0), (3, 0), (4, 0))    # collinear apart
    assert not geometry.segments_intersect((0, 0), (2, 0), (0, 1), (2, 1))    # parallel


def test_that_polygon_checks_catch_spikes_and_repeated_points():
    assert geometry.polygon_problem([(0, 0), (4, 0), (4, 4), (0, 4)]) is None
    assert "folds back" in geometry.polygon_problem([(0, 0), (4, 0), (2, 0), (2, 3)])
    assert "repeats the first" in geometry.polygon_problem([(0, 0), (4, 0), (4, 4), (0, 0)])
    assert "zero-length" in geometry.polygon_problem([(0, 0), (4, 0), (4, 0), (4, 4)])
    # vertex touching a non-adjacent edge (pinched polygon)
    pinched = [(0, 0), (4, 0), (4, 4), (2, 0.0), (0, 4)]
    assert "crosses" in geometry.polygon_problem(pinched)


def test_that_point_in_polygon_works_on_a_non_convex_field():
    L = [(0, 0), (20, 0), (20, 8), (8, 8), (8, 20), (0, 20)]
    assert geometry.point_in_polygon((4, 14), L)
    assert not geometry.point_in_polygon((14, 14), L)
    assert geometry.point_in_polygon((20, 4), L)                  # on the boundary
    assert geometry.distance_outside_polygon((14, 10), L) == pytest.approx(2.0)


SECTIONS = ["field", "field.geodetic_origin", "vehicle_model", "vehicles.0", "vehicles.0.mavlink",
            "formation", "obstacles.0", "guidance", "control", "control.position",
            "control.attitude", "autopilot", "timing", "safety", "sim", "transport"]


def _allowed_keys(data: dict, section: str) -> list[str]:
    d = copy.deepcopy(data)
    node = d
    for p in section.split("."):
        node = node[int(p)] if isinstance(node, list) else node.setdefault(p, {})
    node["zz_not_a_key"] = 1
    with pytest.raises(MissionError) as info:
        mission_from_dict(d)
    msg = str(info.value)
    assert "unknown key" in msg, msg
    return msg.split("(allowed: ")[1].rstrip(")").split(", ")


@pytest.mark.parametrize("section", SECTIONS)
def test_that_every_accepted_key_is_documented(raw160, section):
    doc = (ROOT / "docs" / "mission-schema.md").read_text()
    for key in _allowed_keys(raw160, section):
        # `key`, `parent.key` or `key.<id>` in a table row
        assert re.search(rf"`(?:[\w.]+\.)?{key}[`.]", doc), \
            f"{section}.{key} missing from docs/mission-schema.md"


@pytest.mark.parametrize("model", ["none", "paper", "constant", "gusts", "dryden_like"])
def test_that_every_wind_key_is_documented_and_accepted(raw160, model):
    from companion.mission.schema import WIND_MODEL_KEYS

    doc = (ROOT / "docs" / "mission-schema.md").read_text()
    d = copy.deepcopy(raw160)
    d["wind"] = {"model": model}
    cfg = mission_from_dict(d).wind.as_config()
    assert tuple(cfg) == ("model",) + WIND_MODEL_KEYS[model]
    for key in WIND_MODEL_KEYS[model]:
        assert f"`{key}`" in doc, key


def test_that_the_receive_map_builds_the_formation_graph():
    from companion.formation import graph

    m = load_mission(FIELD160)
    g = graph.FormationGraph.from_receive_map(m.leader.id, m.formation.receive_map())
    assert g.leader_id == "uav1" and set(g.follower_ids) == {"uav2", "uav3"}


@pytest.mark.parametrize("path", ALL_MISSIONS, ids=lambda p: p.name)
def test_that_the_guidance_block_feeds_apf_params_and_the_coverage_planner(path):
    from companion.guidance import apf
    from companion.guidance import coverage as cov

    m = load_mission(path)
    params = apf.ApfParams(**m.guidance.apf_kwargs())
    for key, value in m.guidance.apf_kwargs().items():
        assert getattr(params, key) == value, key
    kw = m.guidance.coverage_kwargs()
    offsets_xy = [o.offset_enu_m[:2] for o in m.formation.offsets]
    theta = cov.lane_direction_rad(kw["lane_direction"], m.field.boundary_enu_m)
    band = cov.formation_band(offsets_xy, m.field.swath_width_m, theta)
    spacing = cov.lane_spacing_for(band, m.field.lane_overlap_m)
    plan = cov.plan_coverage(m.field.boundary_enu_m, spacing, band_m=band,
                             start_xy_enu_m=m.leader.start_enu_m[:2], **kw)
    assert plan.area_m2 == pytest.approx(m.field.area_m2)
    assert plan.lane_direction_rad == pytest.approx(theta)
    assert plan.n_lanes >= 1 and 0.0 < plan.lane_spacing_m <= spacing + 1e-9
    # the lanes, each spraying its band, reach across the whole field (cross-track axis n)
    n = np.array([-math.sin(theta), math.cos(theta)])
    lanes = np.asarray(plan.lanes_xy_enu_m) @ n                      # (n_lanes, 2 ends)
    assert np.allclose(lanes[:, 0], lanes[:, 1])                      # lanes run along u
    gaps = np.diff(np.sort(lanes[:, 0]))
    assert np.all(gaps <= plan.lane_spacing_m + 1e-9)
    field = np.asarray(m.field.boundary_enu_m) @ n
    assert lanes.min() + min(band) <= field.min() + 1e-6
    assert lanes.max() + max(band) >= field.max() - 1e-6
    # and the polyline starts at the lane end nearest the leader's start
    start = np.asarray(m.leader.start_enu_m[:2])
    ends = np.asarray(plan.lanes_xy_enu_m)[[0, -1]].reshape(-1, 2)
    assert np.linalg.norm(plan.waypoints_xy_enu_m[0] - start) == pytest.approx(
        np.min(np.linalg.norm(ends - start, axis=1)))


def test_that_the_control_blocks_build_the_position_law_and_the_inner_loop():
    from companion.formation import position
    from sim_bridge.autopilot import inner_loop as inner

    for path in ALL_MISSIONS:
        m = load_mission(path)
        p = position.PositionSmcParams(**m.position_smc_kwargs())
        assert p.mass_kg == m.vehicle_model.mass_kg
        cfg = inner.InnerLoopConfig(**m.inner_loop_kwargs())
        assert cfg.kind == m.autopilot.inner_loop


def test_that_the_mission_defaults_match_the_implementations_defaults(raw160):
    from companion.formation import position
    from sim_bridge.autopilot import inner_loop as inner

    d = copy.deepcopy(raw160)
    d.pop("control"), d.pop("autopilot")
    m = mission_from_dict(d)
    ours = position.PositionSmcParams(**m.position_smc_kwargs())
    theirs = position.PositionSmcParams(mass_kg=1.6, drag_n_s_m=m.vehicle_model.drag_trans_n_s_m)
    assert ours == theirs
    # the mission's default inner loop is px4 (issue 8); InnerLoopConfig's own default kind
    # stays the paper's aiftsmc (Fleet, calibration); every other default must agree
    assert m.autopilot.inner_loop == "px4"
    assert inner.InnerLoopConfig(**m.inner_loop_kwargs()) == inner.InnerLoopConfig(kind="px4")


def test_that_the_estimate_robustness_keys_reach_the_law_and_the_estimators(raw160):
    from companion.formation.position import PositionSmcParams
    from companion.offboard.wiring import estimators_from_mission

    m = mission_from_dict(copy.deepcopy(raw160))
    assert m.control.velocity_blend_omega_rad_s == 3.0
    assert PositionSmcParams(**m.position_smc_kwargs()).adapt_dead_zone_m_s == 0.3
    est = estimators_from_mission(m)
    assert all(e._blend is not None and e._blend.omega == 3.0 for e in est.values())
    d = copy.deepcopy(raw160)
    del d["control"]["velocity_blend_omega_rad_s"], d["control"]["position"]["adapt_dead_zone_m_s"]
    m0 = mission_from_dict(d)
    assert m0.control.velocity_blend_omega_rad_s == 0.0
    assert PositionSmcParams(**m0.position_smc_kwargs()).adapt_dead_zone_m_s == 0.0


def test_that_the_adaptation_dead_zone_is_refused_in_the_attitude_block_and_bounded(raw160):
    d = copy.deepcopy(raw160)
    d["control"]["attitude"]["adapt_dead_zone_m_s"] = 0.1
    _fails(d, "control.attitude.adapt_dead_zone_m_s", "unknown key")
    d = copy.deepcopy(raw160)
    d["control"]["position"]["adapt_dead_zone_m_s"] = -0.1
    _fails(d, "control.position.adapt_dead_zone_m_s", ">= 0")
    d = copy.deepcopy(raw160)
    d["control"]["velocity_blend_omega_rad_s"] = "fast"
    _fails(d, "control.velocity_blend_omega_rad_s")


def test_that_the_removed_hover_before_landing_key_is_refused_saying_to_delete_it(raw160):
    d = copy.deepcopy(raw160)
    d["timing"]["hover_before_landing_s"] = 2.0
    err = _fails(d, "timing.hover_before_landing_s", "was removed", "delete it")
    assert "never held the vehicles" in str(err)
    assert "hover_before_landing_s" not in FIELD160.read_text()    # the shipped missions load
