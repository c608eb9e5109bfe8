"""`companion fly --vehicle / --peers / --distributed`: wrong command lines get an error that
names the option and what is wrong, before anything is started."""

from __future__ import annotations

import pytest

from companion.cli import main
from companion.exit_codes import EXIT_MISSION_ERROR

MISSION = "missions/field160.yaml"
AP = "udpin:127.0.0.1:1"
PEERS = "udpout:127.0.0.1:2"


@pytest.mark.parametrize("args, words", [
    (["--vehicle", "uav9", "--connect", AP, "--peers", PEERS],
     ["--vehicle", "'uav9' is not in the mission", "uav1", "uav2", "uav3"]),
    (["--peers", PEERS], ["--peers", "needs --vehicle"]),
    (["--vehicle", "uav2", "--connect", AP], ["--peers", "uav2 needs --peers"]),
    (["--vehicle", "uav2", "--peers", PEERS], ["--connect", "exactly one", "got 0"]),
    (["--vehicle", "uav2", "--connect", AP, "--connect", AP, "--peers", PEERS],
     ["--connect", "got 2"]),
    (["--vehicle", "uav2", "--sitl", "--peers", PEERS, "--connect", AP],
     ["--vehicle", "not with --sitl"]),
    (["--distributed"], ["--distributed", "needs --sitl"]),
    (["--sitl", "--distributed", "--lockstep"], ["--lockstep", "not with --distributed"]),
    (["--sitl", "--distributed", "--kill-companion", "uav9@5"],
     ["--kill-companion", "'uav9@5'", "uav1"]),
    (["--sitl", "--distributed", "--peer-drop", "uav3"], ["--peer-drop", "VEHICLE@"]),
    (["--sitl", "--kill-companion", "uav2@5"], ["--kill-companion", "needs --sitl --distributed"]),
    (["--sitl", "--mission-duration-s", "5"],
     ["--mission-duration-s", "only with --vehicle or --distributed"]),
])
def test_bad_per_vehicle_command_lines(args, words, capsys, tmp_path):
    rc = main(["fly", MISSION, "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert rc == EXIT_MISSION_ERROR, err
    assert err.startswith("companion fly: error: ")
    for w in words:
        assert w in err, (w, err)
    assert list(tmp_path.iterdir()) == []           # nothing started, nothing written


def test_bad_fleet_clock_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as ex:
        main(["fly", MISSION, "--vehicle", "uav2", "--fleet-clock", "gps"])
    assert ex.value.code == 2
    assert "--fleet-clock" in capsys.readouterr().err
