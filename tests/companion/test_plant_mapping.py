"""One mission -> plant mapping: the `--sitl` plant (in a thread, or from its JSON file in a
process) is configured like the in-process plant of `companion sim`."""

from __future__ import annotations

from pathlib import Path

import pytest

from companion.mission import load_mission
from companion.plant import bridge_config_for, inner_loop_for, wind_for
from sim_bridge.bridge import SimBridge
from sim_bridge.config import BridgeConfig, load_config_file

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
PATHS = [MISSIONS / "field160.yaml", MISSIONS / "examples" / "field160_paper_literal.yaml",
         MISSIONS / "examples" / "calm.yaml", MISSIONS / "examples" / "l_field.yaml"]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: p.name)
def test_that_the_sitl_plant_flies_the_inner_loop_airframe_and_wind_of_companion_sim(path,
                                                                                     tmp_path):
    mission = load_mission(path)
    cfg = bridge_config_for(mission)
    cfg.write_json(tmp_path / "plant.json")
    from_file = load_config_file(tmp_path / "plant.json")
    assert from_file == cfg                                       # exact JSON round trip
    for c in (cfg, from_file):
        bridge = SimBridge(c)                                     # builds the plant, no I/O
        assert bridge.fleet.inner_loop == inner_loop_for(mission)
        assert bridge.vehicle_params == mission.vehicle_params()
        for t in (0.0, 7.3, 41.0):
            for got, want in zip(bridge.fleet.wind.force_torque(t),
                                 wind_for(mission).force_torque(t)):
                assert got.tolist() == want.tolist()


def test_that_an_unknown_inner_loop_gain_in_a_config_is_a_clear_error():
    cfg = BridgeConfig(inner_loop_gains={"c9": 1.0})
    with pytest.raises(ValueError, match="inner_loop_gains"):
        SimBridge(cfg)
