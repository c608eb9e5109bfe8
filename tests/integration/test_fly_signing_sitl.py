"""Tier 3 (MAVLink): `companion fly --sitl --lockstep` with MAVLink 2 signing, end to end.

The companion provisions each vehicle of a fresh (unkeyed) sim_bridge with SETUP_SIGNING, then
flies field160 signing everything; the plant rejects nothing, and the flight passes the same
checks as the unsigned lockstep run (tests/integration/test_fly_field160_sitl.py).  A keyed plant
without provisioning gives a log bit-identical to the unsigned run (docs/reliability.md says how
that was measured; not repeated here: one more 90 s flight).  Bad key files stop the CLI before
anything starts.
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from test_fly_field160_sitl import (
    FIELD160,
    PX4_NOT_COMPARED,
    ROOT,
    _agrees_with_in_process,
    _fly,
    in_process,  # noqa: F401 - the fixture the test below takes
)

from companion.transport.signing import load_signing_key, write_signing_key


@pytest.mark.timeout(600)      # 90 s of flight; 3-4x that on a loaded 2-core machine
def test_that_a_provisioned_signed_companion_flies_field160_like_the_unsigned_one(tmp_path,
                                                                                  in_process):  # noqa: F811
    key_file = tmp_path / "fleet.key"
    key = write_signing_key(key_file)
    summary = _fly(tmp_path / "fly", "--lockstep", "--signing-key-file", str(key_file),
                   "--provision-signing")
    sig = summary["signing"]
    assert sig["key_fingerprint"] == key.fingerprint and sig["provisioned"] is True
    plant = sig["plant"]
    assert plant["signing_setup_accepted"] == 3                # one key per vehicle, once
    assert not any(k.startswith("signing_rejected") for k in plant), plant
    # everything the plant got after its key is correctly signed: all but the few messages
    # sent before SETUP_SIGNING arrived (heartbeat, lockstep setpoints)
    assert 0 <= sig["sent_signed"] - plant["signing_accepted"] <= 3 * 20
    assert sig["received"]["ok"] > 10 * sig["received"].get("unsigned", 0)
    assert sig["dropped"] == {}
    assert summary["bridge_lockstep_timeouts"] == 0 and summary["lockstep_stalls"] == 0
    _agrees_with_in_process(tmp_path / "fly", in_process, PX4_NOT_COMPARED)
    for tlog in (tmp_path / "fly").glob("mavlink-*.tlog"):     # the key never reaches a log
        assert key.secret not in tlog.read_bytes()
    assert key.secret.hex() not in (tmp_path / "fly" / "sim_bridge.log").read_text()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "companion.cli", "fly", str(FIELD160), "--sitl",
                           "--quiet", "--no-plots", *args], cwd=ROOT,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True,
                          text=True, timeout=120)


@pytest.mark.timeout(120)
def test_that_a_key_file_others_can_read_or_no_key_stops_the_cli_before_anything_starts(
        tmp_path):
    key_file = tmp_path / "open.key"
    write_signing_key(key_file)
    os.chmod(key_file, 0o644)
    proc = _cli("--signing-key-file", str(key_file), "--out", str(tmp_path / "a"))
    assert proc.returncode == 3, proc.stderr
    assert str(key_file) in proc.stderr and "chmod 600" in proc.stderr
    assert "sim_bridge (process)" not in proc.stderr and not (tmp_path / "a" / "log.csv").exists()
    os.chmod(key_file, 0o600)
    assert load_signing_key(key_file).secret.hex() not in proc.stderr + proc.stdout
    proc = _cli("--provision-signing", "--out", str(tmp_path / "b"))
    assert proc.returncode == 3 and "--provision-signing: needs a key" in proc.stderr
    assert "sim_bridge (process)" not in proc.stderr
