"""Parameter protocol of sim_bridge against PX4 SITL's replies."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest

from sim_bridge.autopilot.params import ParamStore, ParamType, decode_bytewise, encode_bytewise

from _sb_client import running_bridge

pytestmark = pytest.mark.timeout(60)

OBSERVED = json.loads((Path(__file__).parents[1] / "fixtures" / "sim_bridge" /
                       "px4_sitl_observed.json").read_text())


def _raw_hex(value: float) -> str:
    return struct.pack(">f", value).hex()


def test_that_bytewise_encoding_round_trips_and_matches_px4_bits():
    assert _raw_hex(encode_bytewise(10040, ParamType.INT32)) == "00002738"
    assert decode_bytewise(encode_bytewise(-7, ParamType.INT32), ParamType.INT32) == -7
    assert decode_bytewise(encode_bytewise(0.5, ParamType.REAL32), ParamType.REAL32) == 0.5
    store = ParamStore()
    assert len(store) == OBSERVED["param_request_list"]["param_count"] == 888


def test_that_param_reads_by_name_return_px4_types_values_and_indices():
    with running_bridge() as (bridge, (c,)):
        for name, ref in OBSERVED["param_request_read_by_name"].items():
            m = c.param_read(name)
            assert m is not None, name
            assert (m.param_type, m.param_count, m.param_index) == \
                (ref["param_type"], ref["param_count"], ref["param_index"]), name
            assert _raw_hex(m.param_value) == ref["raw_float_hex"], name
        assert c.param_read("NOT_A_PARAM_X", timeout_s=0.5) is None       # PX4 stays silent
        m = c.param_read(index=0)
        assert m.param_id == OBSERVED["param_request_read_index0"]["param_id"]


def test_that_param_set_is_echoed_and_takes_effect_per_vehicle():
    with running_bridge(n_vehicles=2) as (bridge, (c0, c1)):
        assert decode_bytewise(c1.param_read("MAV_SYS_ID").param_value, ParamType.INT32) == 2
        c0.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 5.0, 9)
        echo = c0.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MIS_TAKEOFF_ALT")
        assert echo.param_value == 5.0
        c0.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", encode_bytewise(4, ParamType.INT32), 6)
        echo = c0.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OBL_RC_ACT")
        assert decode_bytewise(echo.param_value, ParamType.INT32) == 4
        assert bridge.vehicles[0].params.get("COM_OBL_RC_ACT") == 4
        assert bridge.vehicles[1].params.get("MIS_TAKEOFF_ALT") == 2.5
        c0.mav.param_set_send(1, 1, b"NOT_A_PARAM_X", 1.0, 9)
        c0.mav.param_set_send(1, 1, b"MPC_THR_HOVER", float("nan"), 9)
        echo = c0.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_THR_HOVER")
        assert echo.param_value == 0.5                                   # NaN refused
        assert bridge.stats()["sysid1"]["param_unknown"] == 1


def test_that_param_request_list_sends_every_parameter_then_the_hash():
    with running_bridge(speed=4.0) as (bridge, (c,)):
        c.mav.param_request_list_send(1, 1)
        seen = {}
        while len(seen) < 889:
            m = c.recv("PARAM_VALUE", 5.0)
            seen[m.param_index] = m.param_id
        assert set(seen) == set(range(888)) | {65535}
        assert seen[65535] == "_HASH_CHECK"
