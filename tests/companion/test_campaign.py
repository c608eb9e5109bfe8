"""`companion campaign`: spec, deterministic flights, restartable results, statistics, and
real runs on Dask (a local cluster, and a scheduler this test starts)."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
import pytest

from companion.campaign.flight import run_flight
from companion.campaign.results import CampaignMismatch, ResultsFile, read_rows
from companion.campaign.run import run_campaign
from companion.campaign.spec import Ranges, draw_conditions, load_campaign
from companion.campaign.summary import mean_ci, summarise, wilson
from companion.cli import main
from companion.errors import MissionError

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "campaigns" / "smoke.yaml"


_COMPARED = ("formation_rms_worst_m", "leader_rms_m", "min_separation_m", "max_tilt_deg")


def _write(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "c.yaml"
    p.write_text(textwrap.dedent(body).replace("MISSION", str(ROOT / "missions/field160.yaml")))
    return p


def test_campaign_errors_name_the_key(tmp_path):
    bad = [("controllers: [aiftsmc, lqr]", "controllers[1]"),
           ("ranges: {mass_factor: [1.3, 0.9]}", "ranges.mass_factor"),
           ("ranges: {wind_speed: [0, 1]}", "ranges.wind_speed"),
           ("flights_per_controller: 0", "flights_per_controller")]
    for line, key in bad:
        text = "version: 1\nmission: MISSION\nflights_per_controller: 3\n" + line + "\n"
        if line.startswith("flights_per_controller"):
            text = "version: 1\nmission: MISSION\n" + line + "\n"
        with pytest.raises(MissionError) as err:
            load_campaign(_write(tmp_path, text))
        assert key in str(err.value), (line, str(err.value))


def test_conditions_are_deterministic_in_range_and_shared_by_the_controllers():
    spec = load_campaign(SMOKE)
    items = spec.flights()
    assert len(items) == 20
    by_index: dict[int, list[dict]] = {}
    for it in items:
        by_index.setdefault(it["index"], []).append(it)
    for k, group in by_index.items():
        cond = [{key: v for key, v in it.items() if key not in ("flight_id", "controller")}
                for it in group]
        assert all(c == cond[0] for c in cond)          # same conditions for every law
        assert cond[0] == {key: v for key, v in
                           {**draw_conditions(spec.seed, k, spec.ranges),
                            "index": k, "mission_path": spec.mission_path,
                            "duration_limit_s": 12.0}.items()}
    r = Ranges()
    for it in items:
        assert 0.8 <= it["mass_factor"] <= 1.2 and 0.0 <= it["setpoint_delay_s"] <= 0.08
        assert it["estimator"] in ("ekf", "ideal")
        assert (it["estimator"] == "ideal") == (it["estimator_scale"] == 0.0)
        assert max(abs(v) for v in it["heading_offsets_deg"]) <= r.start_heading_spread_deg
        assert it["rotor_loss"] == 0.0 or 0.1 <= it["rotor_loss"] <= 0.3
        assert 0 <= it["rotor_loss_motor"] <= 3 and 0 <= it["rotor_loss_vehicle"] <= 7
    assert draw_conditions(1, 0, r) != draw_conditions(1, 1, r)
    # the rotor-loss draws come last: the other conditions of an index do not depend on them
    other = Ranges(rotor_thrust_loss=(0.2, 0.2), rotor_loss_fraction=1.0)
    a, b = draw_conditions(1, 4, r), draw_conditions(1, 4, other)
    assert b["rotor_loss"] == 0.2
    for key in a:
        if not key.startswith("rotor_loss"):
            assert a[key] == b[key], key
    losses = [draw_conditions(3, k, r)["rotor_loss"] for k in range(200)]
    assert 70 <= sum(v > 0.0 for v in losses) <= 130          # rotor_loss_fraction 0.5


def test_a_rotor_loss_reaches_the_plant_and_the_row():
    import dataclasses

    from companion.campaign.flight import build_fleet
    from companion.mission import load_mission

    spec = load_campaign(SMOKE)
    item = dict(spec.flights()[0], rotor_loss=0.25, rotor_loss_vehicle=4, rotor_loss_motor=2,
                duration_limit_s=3.0)
    mission = load_mission(item["mission_path"])
    mission = dataclasses.replace(mission, control=dataclasses.replace(
        mission.control, law=item["controller"]))
    fleet = build_fleet(mission, item, 5.0)
    eff = np.ones((3, 4))
    eff[1, 2] = 0.75                     # vehicle index 4 % 3 = 1 (uav2), motor index 2
    assert np.array_equal(fleet._motor_eff, eff)
    row = run_flight(item)
    assert row["error"] == "" and row["rotor_loss"] == 0.25
    assert row["rotor_loss_vehicle"] == "uav2" and row["rotor_loss_motor"] == 3
    assert run_flight(dict(item, rotor_loss=0.0))["rotor_loss_vehicle"] == ""


def test_a_flight_is_deterministic_from_its_item():
    item = load_campaign(SMOKE).flights()[3]
    a, b = run_flight(item), run_flight(item)
    assert a["error"] == "" and a["controller"] == "px4_position"
    for key in _COMPARED:
        assert math.isfinite(a[key]) and a[key] == b[key], key


def test_results_file_resumes_cuts_a_torn_row_and_refuses_another_campaign(tmp_path):
    path = tmp_path / "flights.csv"
    rf = ResultsFile(path, "abc")
    rf.append({"flight_id": "pid-00000", "controller": "pid", "index": 0, "all_passed": True,
               "leader_rms_m": 0.1})
    with path.open("a") as f:
        f.write("pid-00001,pid,1,12")                   # killed mid-row
    again = ResultsFile(path, "abc")
    assert again.done_ids == {"pid-00000"}
    rows = read_rows(path)
    assert len(rows) == 1 and rows[0]["leader_rms_m"] == 0.1 and rows[0]["all_passed"] is True
    with pytest.raises(CampaignMismatch):
        ResultsFile(path, "other")


def test_statistics():
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])
    assert m == 2.0 and hi - m == pytest.approx(4.302652729911275 * 1.0 / math.sqrt(3))
    p, lo, hi = wilson(0, 10)
    assert p == 0.0 and lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    rows = []
    for k in range(10):
        for law, off in (("aiftsmc", 0.0), ("pid", 0.05), ("linear_smc", 0.0)):
            rows.append(dict(controller=law, index=k, all_passed=law != "pid",
                             safety_failed=False, formation_rms_worst_m=0.01 * k + off,
                             leader_rms_m=0.1 + 0.001 * (k % 3) * (1 if law == "aiftsmc" else -1),
                             min_separation_m=0.9, min_clearance_m=0.5, coverage_pct=99.0,
                             max_tilt_deg=10.0))
    s = summarise(rows)
    assert s["controllers"]["pid"]["check_failure_rate"][0] == 1.0
    pid = s["paired_vs_aiftsmc"]["pid"]
    assert pid["formation_rms_worst_m"]["verdict"] == "AIFTSMC wins"
    assert s["paired_vs_aiftsmc"]["linear_smc"]["formation_rms_worst_m"]["verdict"] == "tie"
    assert s["paired_vs_aiftsmc"]["linear_smc"]["leader_rms_m"]["verdict"] == "AIFTSMC loses"


@pytest.fixture(scope="module")
def warm_kernels():
    """Compile (or load) every flight kernel once in this process, so the Dask workers
    find them in the on-disk cache instead of compiling them each."""
    run_flight(dict(load_campaign(SMOKE).flights()[0], duration_limit_s=1.0))


def test_smoke_campaign_on_a_local_dask_cluster_and_resume(tmp_path, warm_kernels, capsys):
    out = tmp_path / "smoke"
    assert main(["campaign", str(SMOKE), "--out", str(out), "--workers", "2", "--quiet",
                 "--max-flights", "12"]) == 0
    assert len(read_rows(out / "flights.csv")) == 12
    first = (out / "flights.csv").read_text()
    assert main(["campaign", str(SMOKE), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "8 flown now" in text and "12 were done before" in text
    assert (out / "flights.csv").read_text().startswith(first)      # earlier rows untouched
    rows = read_rows(out / "flights.csv")
    assert sorted(r["flight_id"] for r in rows) == sorted(f["flight_id"] for f in
                                                          load_campaign(SMOKE).flights())
    assert all(r["error"] == "" for r in rows)
    assert {r["controller"] for r in rows} == {"aiftsmc", "linear_smc", "pid", "px4_position"}
    for name in ("summary.md", "summary.json", "boxplots.png", "failure_vs_severity.png"):
        assert (out / name).stat().st_size > 0
    assert "paired" in (out / "summary.md").read_text().lower()


def test_campaign_on_an_existing_scheduler(tmp_path, warm_kernels):
    from distributed import LocalCluster

    c = _write(tmp_path, """\
        version: 1
        name: sched
        mission: MISSION
        controllers: [aiftsmc, pid]
        flights_per_controller: 2
        seed: 5
        flight_duration_limit_s: 12.0
        """)
    spec = load_campaign(c)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=":0", scheduler_port=0) as cluster:
        run = run_campaign(spec, tmp_path / "out", scheduler=cluster.scheduler_address,
                           progress=False)
        assert run.flown == 4 and run.workers == 1
    rows = read_rows(tmp_path / "out" / "flights.csv")
    assert sorted(r["flight_id"] for r in rows) == ["aiftsmc-00000", "aiftsmc-00001",
                                                     "pid-00000", "pid-00001"]
    # the same flights in this process give the same numbers as on the cluster's worker
    local = run_flight(spec.flights()[0])
    got = next(r for r in rows if r["flight_id"] == local["flight_id"])
    # not bit for bit: the worker is another process, whose kernels may be compiled afresh
    # or loaded from the cache, and numpy's SIMD reductions may round differently with
    # another array alignment; a 90 s closed-loop flight amplifies such last-bit differences
    # (CI saw 14 ulp in the formation RMS, 5e-6 relative in the peak tilt).  Another seed or
    # condition moves these metrics by percent.
    for key in _COMPARED:
        assert math.isfinite(local[key]), key
        assert math.isclose(got[key], local[key], rel_tol=1e-4), key
