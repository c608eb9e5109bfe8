"""The fleets `companion bench` flies (scaling: 3-100 vehicles; fly jitter: 3, 10, 20) load."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from companion.bench_missions import n_vehicle_mission
from companion.mission import mission_from_dict

BASE = yaml.safe_load((Path(__file__).resolve().parents[2] / "missions" / "field160.yaml")
                      .read_text())


@pytest.mark.parametrize("n", [3, 10, 20, 30, 100])
def test_that_every_benchmark_fleet_is_a_valid_mission(n):
    # the field160 field is 10 m wide; a line of 10 vehicles needs 10.6 m and was rejected by
    # the loader's too-small-for-the-formation check, which stopped `companion bench`
    mission = mission_from_dict(n_vehicle_mission(BASE, n, 20.0))
    assert len(mission.vehicles) == n
    ys = [v.start_enu_m[1] for v in mission.vehicles]
    assert max(ys) - min(ys) == pytest.approx(n - 1)
    assert mission.sim.duration_limit_s == 20.0


def test_that_a_field_the_fleet_fits_in_is_left_as_it_is():
    d = n_vehicle_mission(BASE, 3, 20.0)
    assert d["field"]["boundary_enu_m"] == BASE["field"]["boundary_enu_m"]
    assert d["field"] is not BASE["field"]
