"""The plant keys of a campaign flight (`companion campaign --sitl`): mass factor, estimate
error scale and seed, motor efficiency, wind table file, setpoint delay -- round trip through
the JSON file form, bad values named, and what the bridge builds (no socket is opened)."""

from __future__ import annotations

import numpy as np
import pytest

from flightcore.errors import ConfigError
from sim_bridge.autopilot.modes import NavState
from sim_bridge.autopilot.types import PlantCommand, PlantMode
from sim_bridge.bridge import SimBridge
from sim_bridge.config import BridgeConfig, load_config_file

EFF = ((1.0, 1.0, 0.75, 1.0), (1.0, 1.0, 1.0, 1.0))


def _table(tmp_path, rows=50, cols=6, value=0.5, name="wind.npy"):
    p = tmp_path / name
    t = np.zeros((rows, cols))
    t[:, 0] = value
    np.save(p, t)
    return str(p)


def _campaign_config(tmp_path, **kw):
    base = dict(n_vehicles=2, mass_factor=1.15, estimator="ekf", estimator_scale=0.5,
                estimator_seed=1234, motor_efficiency=EFF, wind=None,
                wind_table_file=_table(tmp_path), wind_table_dt_s=0.02, setpoint_delay_ticks=4)
    base.update(kw)
    return BridgeConfig(**base)


def test_campaign_keys_round_trip_through_the_json_file(tmp_path):
    cfg = _campaign_config(tmp_path)
    path = tmp_path / "plant.json"
    cfg.write_json(path)
    back = load_config_file(path)
    assert back == cfg
    assert back.motor_efficiency == EFF and back.setpoint_delay_ticks == 4


@pytest.mark.parametrize("key, value, named", [
    ("mass_factor", 0.0, "mass_factor"),
    ("mass_factor", float("nan"), "mass_factor"),
    ("estimator_scale", -0.1, "estimator_scale"),
    ("estimator_seed", 1.5, "estimator_seed"),
    ("motor_efficiency", ((1.0, 1.0, 1.0),) * 2, "motor_efficiency"),
    ("motor_efficiency", ((1.0,) * 4,), "motor_efficiency"),
    ("motor_efficiency", ((1.0, 1.0, 1.0, 1.0), (1.0, 1.0, 1.5, 1.0)), "motor_efficiency[1][2]"),
    ("motor_efficiency", ((1.0, 0.0, 1.0, 1.0), (1.0,) * 4), "motor_efficiency[0][1]"),
    ("wind_table_dt_s", 0.0, "wind_table_dt_s"),
    ("setpoint_delay_ticks", -1, "setpoint_delay_ticks"),
    ("setpoint_delay_ticks", 1.5, "setpoint_delay_ticks"),
])
def test_bad_campaign_values_are_named(tmp_path, key, value, named):
    with pytest.raises(ConfigError) as e:
        _campaign_config(tmp_path, **{key: value})
    assert e.value.path == named


def test_a_bad_wind_table_file_is_named_with_the_problem(tmp_path):
    with pytest.raises(ConfigError, match="cannot read") as e:
        _campaign_config(tmp_path, wind_table_file=str(tmp_path / "absent.npy"))
    assert e.value.path == "wind_table_file"
    with pytest.raises(ConfigError, match=r"shape \(n >= 2, 6\)"):
        _campaign_config(tmp_path, wind_table_file=_table(tmp_path, cols=3, name="bad.npy"))
    with pytest.raises(ConfigError, match="finite"):
        _campaign_config(tmp_path, wind_table_file=_table(tmp_path, value=np.inf, name="bad.npy"))
    with pytest.raises(ConfigError, match="not both"):
        _campaign_config(tmp_path, wind={"model": "paper"})


def test_a_bad_value_in_a_file_names_file_and_key(tmp_path):
    data = _campaign_config(tmp_path).to_dict()
    data["motor_efficiency"][0][2] = 2.0
    with pytest.raises(ConfigError) as e:
        BridgeConfig.from_dict(data, "plant.json")
    assert e.value.path == "plant.json.motor_efficiency[0][2]"


def test_the_bridge_flies_the_campaign_conditions(tmp_path):
    cfg = _campaign_config(tmp_path)
    bridge = SimBridge(cfg)
    rep = bridge.plant_report()
    nominal = bridge.vehicle_params.mass_kg
    assert rep["mass_kg"] == pytest.approx(1.15 * nominal)
    assert rep["autopilot_mass_kg"] == nominal          # the autopilot keeps its model
    assert bridge.vehicles[0].commander.mass_kg == nominal
    assert rep["motor_efficiency"] == [list(r) for r in EFF]
    assert rep["wind_table_rows"] == 50 and rep["wind_force_rms_n"] == pytest.approx(0.5)
    assert bridge.fleet.wind.force_torque(0.5)[0][0] == pytest.approx(0.5)
    assert rep["estimator"] == "ekf" and rep["estimator_seed"] == 1234
    full = BridgeConfig(n_vehicles=2, estimator="ekf")
    assert rep["estimator_pos_slow_std_m"] == pytest.approx(
        [0.5 * s for s in SimBridge(full).plant_report()["estimator_pos_slow_std_m"]])


def test_offboard_setpoints_reach_the_plant_k_ticks_late(tmp_path):
    bridge = SimBridge(_campaign_config(tmp_path, setpoint_delay_ticks=2))
    v = bridge.vehicles[0]
    cmds = [PlantCommand(PlantMode.ATTITUDE, 10.0 + k, (0.0, 0.0, 0.0)) for k in range(5)]
    v.commander.nav = NavState.OFFBOARD
    got = [bridge._delay(0, v, c, 2) for c in cmds]
    # before the queue fills the first one is held (as SetpointDelay in-process)
    assert got == [cmds[0], cmds[0], cmds[0], cmds[1], cmds[2]]
    # out of offboard (PX4's own modes) a command acts at once and the queue restarts
    v.commander.nav = NavState.LAND
    assert bridge._delay(0, v, cmds[4], 2) is cmds[4]
    v.commander.nav = NavState.OFFBOARD
    assert bridge._delay(0, v, cmds[3], 2) is cmds[3]
