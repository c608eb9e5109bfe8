"""TickLog schema, recording paths, CSV round trip and the column documentation check."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from companion.report.log import COL, COLUMN_NAMES, COLUMNS, GROUPS, N_COLUMNS, PHASE_CODE, TickLog

DOC = Path(__file__).resolve().parents[2] / "docs" / "log-format.md"


def _filled_log(n_ticks: int = 7) -> TickLog:
    log = TickLog(["uav1", "uav2"], capacity_ticks=2)  # forces growth
    rng = np.random.default_rng(0)
    for k in range(n_ticks):
        phase = "takeoff" if k < 3 else "coverage"
        log.append_tick(0.01 * k, phase, pos_enu_m=rng.normal(size=(2, 3)),
                        euler_rad=rng.normal(size=(2, 3)), thrust_cmd_n=[15.0, 16.0],
                        motor_thrust_n=rng.uniform(0, 8, size=(2, 4)),
                        gains=rng.uniform(size=(2, 3, 2)), spraying=1.0)
    return log


def test_that_every_registry_column_is_documented_in_log_format_md():
    text = DOC.read_text()
    documented = set(re.findall(r"`([a-z0-9_]+)`", text))
    missing = [c for c in COLUMN_NAMES if c not in documented]
    assert not missing, f"columns missing from {DOC.name}: {missing}"


def test_that_the_column_table_of_log_format_md_is_the_generated_one():
    """The table is pasted from columns_markdown(): a changed unit or meaning must be pasted too."""
    from companion.report.log import columns_markdown

    assert columns_markdown().strip() in DOC.read_text()


def test_that_column_names_are_unique_and_every_column_has_unit_and_meaning():
    assert len(set(COLUMN_NAMES)) == len(COLUMN_NAMES) == N_COLUMNS
    for c in COLUMNS:
        assert c.unit and c.frame and c.description, c


def test_that_groups_map_to_the_named_columns():
    assert COLUMN_NAMES[GROUPS["pos_enu_m"]] == ("pos_enu_x_m", "pos_enu_y_m", "pos_enu_z_m")
    assert COLUMN_NAMES[GROUPS["gains"]] == ("k1_x", "k2_x", "k1_y", "k2_y", "k1_z", "k2_z")
    assert COLUMN_NAMES[GROUPS["motor_thrust_n"]][-1] == "motor_thrust_4_n"


def test_that_append_tick_records_one_row_per_vehicle_and_grows():
    log = _filled_log(7)
    assert len(log) == 14
    arr = log.to_arrays()
    assert list(arr["vehicle"][:4]) == ["uav1", "uav2", "uav1", "uav2"]
    assert arr["phase"][0] == "takeoff" and arr["phase"][-1] == "coverage"
    np.testing.assert_allclose(arr["t_s"][::2], 0.01 * np.arange(7))
    np.testing.assert_array_equal(arr["thrust_cmd_n"][:2], [15.0, 16.0])
    assert np.isnan(arr["torque_cmd_x_n_m"]).all()  # never written -> NaN


def test_that_new_tick_view_and_append_rows_write_the_same_rows():
    a = TickLog(["a", "b", "c"], capacity_ticks=1)
    b = TickLog(["a", "b", "c"], capacity_ticks=1)
    for k in range(5):
        blk = a.new_tick(0.1 * k)
        blk[:, COL["phase"]] = PHASE_CODE["coverage"]
        blk[:, GROUPS["pos_enu_m"]] = np.arange(9.0).reshape(3, 3) + k
    b.append_rows(a.data.copy())
    np.testing.assert_array_equal(a.data, b.data)
    assert a.data[5, COL["vehicle"]] == 2.0


def test_that_unknown_group_raises_and_leaves_the_log_unchanged():
    log = TickLog(["a"])
    with pytest.raises(KeyError, match="pos_ned_m"):
        log.append_tick(0.0, "takeoff", pos_ned_m=[1, 2, 3])
    assert len(log) == 0


def test_that_csv_round_trip_preserves_values_ids_and_phases(tmp_path):
    log = _filled_log(5)
    path = log.to_csv(tmp_path / "log.csv")
    assert path.read_text().splitlines()[0].split(",") == list(COLUMN_NAMES)
    back = TickLog.from_csv(path)
    assert back.vehicle_ids == log.vehicle_ids
    a, b = log.to_arrays(), back.to_arrays()
    for name in COLUMN_NAMES:
        if a[name].dtype.kind in "US":
            np.testing.assert_array_equal(a[name], b[name])
        else:
            np.testing.assert_allclose(b[name], a[name], rtol=1e-9, atol=1e-12, equal_nan=True)


def test_that_appending_csv_in_parts_writes_the_file_to_csv_writes(tmp_path):
    log = _filled_log(6)
    whole = log.to_csv(tmp_path / "whole.csv").read_text()
    part = _filled_log(0)
    n = 0
    for k in range(3):                    # two ticks at a time, as a companion flushes
        part.append_rows(log.data[k * 2 * log.n_vehicles:(k + 1) * 2 * log.n_vehicles])
        n = part.append_csv(tmp_path / "parts.csv", n)
    assert n == len(log.data)
    assert (tmp_path / "parts.csv").read_text() == whole
