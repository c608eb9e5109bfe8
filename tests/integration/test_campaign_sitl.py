"""`companion campaign --sitl`: work items flown as `companion fly --sitl --lockstep` (the
sim_bridge plant in its own process, MAVLink on loopback) get the drawn conditions into the
plant, and fly close to the same item in-process."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from companion.campaign.conditions import wind_table
from companion.campaign.flight import run_flight
from companion.campaign.results import read_rows
from companion.campaign.sitl_flight import MISSION_START_PLANT_S, plant_fields
from companion.campaign.spec import load_campaign
from companion.cli import main
from companion.mission import load_mission

ROOT = Path(__file__).resolve().parents[2]
MISSION = ROOT / "missions" / "field160.yaml"


def _campaign(tmp_path: Path, limit_s: float) -> Path:
    p = tmp_path / "c.yaml"
    # seed 3: flight 0 has a weakened rotor and the ideal estimate, flight 1 the ekf estimate
    p.write_text(textwrap.dedent(f"""\
        version: 1
        name: sitl2
        mission: {MISSION}
        controllers: [aiftsmc]
        flights_per_controller: 2
        seed: 3
        flight_duration_limit_s: {limit_s}
        """))
    return p


def test_a_sitl_campaign_flies_the_drawn_conditions_in_the_plant(tmp_path, capsys):
    c = _campaign(tmp_path, 8.0)
    out = tmp_path / "out"
    assert main(["campaign", str(c), "--sitl", "--out", str(out), "--workers", "1",
                 "--quiet", "--no-plots"]) == 0
    assert "(companion fly --sitl --lockstep)" in capsys.readouterr().out
    spec = load_campaign(c)
    assert '"sitl": true' in (out / "campaign.json").read_text()
    rows = {r["flight_id"]: r for r in read_rows(out / "flights.csv")}
    items = {f["flight_id"]: f for f in spec.flights()}
    assert sorted(rows) == sorted(items) == ["aiftsmc-00000", "aiftsmc-00001"]
    assert {items[k]["estimator"] for k in items} == {"ideal", "ekf"}
    assert {items[k]["rotor_loss"] > 0 for k in items} == {True, False}
    mission = load_mission(MISSION)
    nominal = mission.vehicle_params().mass_kg
    for fid, row in rows.items():
        item = items[fid]
        assert row["error"] == "" and row["sitl"] is True and row["n_checks"] > 0, row
        assert row["mission_completed"] is True
        assert math.isfinite(row["min_separation_m"]) and math.isfinite(row["max_tilt_deg"])
        # what the plant process reported it flew: the item's draw
        assert row["plant_mass_kg"] == pytest.approx(nominal * item["mass_factor"])
        assert row["plant_motor_efficiency_min"] == pytest.approx(1.0 - item["rotor_loss"])
        assert row["plant_estimator"] == item["estimator"]
        assert row["plant_setpoint_delay_ticks"] == 2 * round(item["setpoint_delay_s"] / 0.01)
        fields = plant_fields(mission, item, tmp_path)
        table = np.load(fields["wind_table_file"])
        assert row["plant_wind_rows"] == table.shape[0]
        assert row["plant_wind_force_rms_n"] == pytest.approx(
            float(np.sqrt(np.mean(np.sum(table[:, 0:3] ** 2, axis=1)))))
        # the table is the in-process one behind MISSION_START_PLANT_S of its first row, and
        # mission time 0 came at that plant time
        inproc = wind_table(mission, item, 8.0 + 40.0).table
        lead = round(MISSION_START_PLANT_S / 0.01)
        np.testing.assert_array_equal(table[lead:], inproc)
        assert row["mission_start_plant_s"] == pytest.approx(MISSION_START_PLANT_S, abs=0.02)
    # a resumed campaign cannot mix the modes: the in-process digest is another campaign
    assert main(["campaign", str(c), "--out", str(out), "--workers", "1", "--quiet",
                 "--no-plots"]) != 0


# measured 2026-12-16 (in-process / sitl): separation 0.903 / 0.901 m, tilt 14.25 / 14.32 deg,
# formation RMS 0.0907 / 0.0904 m, leader RMS 0.122 / 0.117 m, clearance 4.173 / 4.166 m
_CLOSE = {"min_separation_m": 0.05, "max_tilt_deg": 1.0, "formation_rms_worst_m": 0.03,
          "leader_rms_m": 0.03, "min_clearance_m": 0.05}


def test_the_same_item_in_process_and_through_sitl_flies_close(tmp_path):
    spec = load_campaign(_campaign(tmp_path, 12.0))
    item = spec.flights()[0]
    sitl = run_flight(dict(item, sitl=True))
    sim = run_flight(dict(item, sitl=False))
    print({k: (sim[k], sitl[k]) for k in _CLOSE})
    assert sitl["error"] == "" and sim["error"] == ""
    # close, not equal: MAVLink carries the state as float32 and quaternions, the companion's
    # estimator filters it, the last 0.5 s is PX4's NAV_LAND, and the wind before mission time
    # 0 is held (the vehicles are on the ground then)
    for k, tol in _CLOSE.items():
        assert abs(sitl[k] - sim[k]) <= tol, (k, sim[k], sitl[k])
