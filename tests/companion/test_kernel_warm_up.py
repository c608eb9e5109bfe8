"""The flight's kernel warm-up covers every cached kernel of companion.

`companion fly` prints "compiling flight kernels, first run only" when `cache_is_warm()` is
False; a kernel the warm-up never compiles kept it False for ever (the line on every run).
"""

from __future__ import annotations

import io
from pathlib import Path

from companion.kernels import cache_is_warm, warm_up_flight_kernels
from companion.mission import load_mission
from companion.plan import build_flight_plan

ROOT = Path(__file__).resolve().parents[2]


def test_that_after_the_warm_up_the_cache_is_warm_and_a_second_warm_up_says_nothing():
    mission = load_mission(ROOT / "missions" / "field160.yaml")
    plan = build_flight_plan(mission)
    warm_up_flight_kernels(mission, plan, file=io.StringIO())
    assert cache_is_warm()
    said = io.StringIO()
    warm_up_flight_kernels(mission, plan, file=said)
    assert said.getvalue() == ""
