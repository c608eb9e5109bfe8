"""Tier 3 (MAVLink): the README's first command on a fresh machine.

`companion fly missions/field160.yaml --sitl` exactly as the README gives it (speed 1, the plant
as a child process), with an empty numba cache directory, so every kernel of the companion and
of the plant is compiled in this run: it must say so first, compile before anything flies, and
fly the whole mission with every check passed.  Fails on timeout, never skips.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(900)
def test_that_the_readme_first_command_flies_from_an_empty_kernel_cache(tmp_path):
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    companion = Path(sys.executable).parent / "companion"
    assert companion.exists(), companion
    run = subprocess.run([str(companion), "fly", "missions/field160.yaml", "--sitl"], cwd=ROOT,
                         env=env, capture_output=True, text=True, timeout=840,
                         stdin=subprocess.DEVNULL)
    report = f"exit {run.returncode}\n{run.stdout[-4000:]}\n{run.stderr[-3000:]}"
    assert "compiling flight kernels, first run only" in run.stderr, report
    assert "compiling plant kernels, first run only" in run.stderr, report
    # the compile lines come before the plant starts
    assert run.stderr.index("compiling flight kernels") < run.stderr.index("sim_bridge (process)")
    assert run.returncode == 0, report
    assert "requirements: ALL PASSED" in run.stdout, report
    summary = json.loads((ROOT / "runs" / "field160-fly" / "summary.json").read_text())
    assert summary["flight_status"] == "COMPLETED", summary["flight_message"]
    assert summary["vehicle_clock"]["rate"] <= 1.0 + 1e-9
    # it flew at the vehicles' pace: no mission-time jump and not much held
    assert summary["mission_holds"]["largest_s"] < 1.0, summary["mission_holds"]
    assert any(cache.rglob("*.nbi")), "nothing was cached"
