"""``python -m sim_bridge`` as a user runs it (subprocess), and a bench smoke check."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from _sb_client import Client, free_port_block

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.timeout(60)


def test_that_the_cli_serves_a_mission_config_on_the_requested_ports_and_reports_stats(tmp_path):
    config = tmp_path / "field160-plant.json"
    made = subprocess.run([sys.executable, "-m", "companion.cli", "sitl-config",
                           str(ROOT / "missions" / "field160.yaml"), "-o", str(config)],
                          cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert made.returncode == 0, made.stderr
    local, remote = free_port_block(3), free_port_block(3)
    client = Client(remote + 2, sysid=3)
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "sim_bridge", "--config", str(config),
             "--speed", "4", "--duration", "6", "--base-port", str(local), "--remote-base-port",
             str(remote), "--gcs-port", "0", "--stats"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        hb = client.wait_heartbeat(20)
        assert hb.get_srcSystem() == 3 and hb.autopilot == 12
        assert client.command_result(512, 148) == 0
        out, err = proc.communicate(timeout=30)
    finally:
        client.close()
    assert proc.returncode == 0, err
    assert f"vehicle 2: sysid 3, binds {local + 2}" in out
    assert "simulated 6.0 s" in out
    assert '"cmd_512_result_0": 1' in out


def test_that_the_removed_mission_option_says_what_to_run_instead():
    proc = subprocess.run([sys.executable, "-m", "sim_bridge", "--mission",
                           str(ROOT / "missions" / "field160.yaml"), "--duration", "1"],
                          cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2, proc
    assert "--mission" in proc.stderr and "companion sitl-config" in proc.stderr, proc.stderr
    assert "--config" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_that_a_config_file_with_an_unknown_key_is_refused_naming_file_and_key(tmp_path):
    bad = tmp_path / "plant.json"
    bad.write_text('{"n_vehicles": 2, "sysid_bsae": 4}')
    proc = subprocess.run([sys.executable, "-m", "sim_bridge", "--config", str(bad),
                           "--duration", "1"], cwd=ROOT, capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2, proc
    assert f"{bad}.sysid_bsae: unknown key" in proc.stderr, proc.stderr


def test_that_the_cli_rejects_a_bad_configuration_with_a_message():
    proc = subprocess.run([sys.executable, "-m", "sim_bridge", "--vehicles", "0",
                           "--duration", "1"], cwd=ROOT, capture_output=True, text=True,
                          timeout=30)
    assert proc.returncode == 2 and "n_vehicles" in proc.stderr


def test_that_the_bench_closed_loop_answers_every_period_in_lockstep():
    # The speed itself is the benchmark's to print (`python -m sim_bridge --bench`, ~20x on an
    # idle 2-core machine), never a timed assert here.
    from sim_bridge.bench import _measure
    factor, bridge = _measure(3, True, 2.0, warmup_s=0.5)
    assert bridge.t_s == pytest.approx(2.5)
    assert bridge.lockstep_timeouts == 0
    for sysid in ("sysid1", "sysid2", "sysid3"):   # 100 Hz of vehicle time: 250 in 2.5 s
        assert bridge.stats()[sysid]["setpoints_accepted"] >= 240, bridge.stats()[sysid]
    assert factor > 0.0
