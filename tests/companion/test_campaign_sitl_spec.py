"""`companion campaign --sitl` bookkeeping (no flight): the mode is part of the digest and of
every work item, in-process campaigns keep their digest, and a results file keeps its own
columns when resumed; the plant fields of an item carry its draw."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from companion.campaign.conditions import motor_efficiency, start_yaws_rad
from companion.campaign.results import COLUMNS, SITL_COLUMNS, ResultsFile, read_rows
from companion.campaign.sitl_flight import MISSION_START_PLANT_S, plant_fields
from companion.campaign.spec import load_campaign
from companion.mission import load_mission
from sim_bridge.config import BridgeConfig

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "campaigns" / "smoke.yaml"


def test_sitl_is_in_the_digest_and_the_items_and_in_process_keeps_its_digest():
    spec = load_campaign(SMOKE)
    assert spec.sitl is False
    d = dataclasses.asdict(spec)
    del d["sitl"]                 # the digest as it was computed before --sitl existed
    d["mission_sha256"] = hashlib.sha256(Path(spec.mission_path).read_bytes()).hexdigest()
    old = hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]
    assert spec.digest() == old
    sitl = dataclasses.replace(spec, sitl=True)
    assert sitl.digest() != spec.digest()
    assert all(f["sitl"] for f in sitl.flights())
    assert not any("sitl" in f for f in spec.flights())    # in-process items as before


def test_a_resumed_results_file_keeps_its_own_columns(tmp_path):
    path = tmp_path / "flights.csv"
    ResultsFile(path, "abc").append({"flight_id": "a-0", "controller": "a"})
    again = ResultsFile(path, "abc", COLUMNS + SITL_COLUMNS)
    assert again.columns == COLUMNS
    again.append({"flight_id": "a-1", "controller": "a", "plant_mass_kg": 1.0})
    rows = read_rows(path)
    assert [r["flight_id"] for r in rows] == ["a-0", "a-1"]
    assert set(rows[1]) == set(COLUMNS)
    new = ResultsFile(tmp_path / "s.csv", "abc", COLUMNS + SITL_COLUMNS)
    new.append({"flight_id": "b-0", "plant_mass_kg": 1.25, "sitl": True})
    row = read_rows(tmp_path / "s.csv")[0]
    assert row["plant_mass_kg"] == 1.25 and row["sitl"] is True


def test_plant_fields_carry_the_draw(tmp_path):
    spec = load_campaign(SMOKE)
    mission = load_mission(spec.mission_path)
    item = next(f for f in spec.flights() if f["rotor_loss"] > 0 and f["estimator"] == "ekf")
    fields = plant_fields(mission, item, tmp_path)
    assert fields["mass_factor"] == item["mass_factor"]
    assert fields["estimator_scale"] == item["estimator_scale"]
    assert fields["estimator_seed"] == item["flight_seed"]
    np.testing.assert_array_equal(fields["motor_efficiency"], motor_efficiency(mission, item))
    assert np.array(fields["motor_efficiency"]).min() == pytest.approx(1 - item["rotor_loss"])
    np.testing.assert_allclose(fields["start_yaw_rad"], start_yaws_rad(mission, item))
    assert fields["setpoint_delay_ticks"] == 2 * round(item["setpoint_delay_s"] / 0.01)
    table = np.load(fields["wind_table_file"])
    lead = round(MISSION_START_PLANT_S / 0.01)
    assert (table[:lead] == table[lead]).all()
    # the plant accepts them
    cfg = BridgeConfig(n_vehicles=len(mission.vehicles), **fields)
    assert cfg.motor_efficiency == fields["motor_efficiency"]
