"""The link-fault table of docs/reliability.md: field160 through sim_bridge.faultproxy.

Each row runs ``companion fly missions/field160.yaml --sitl --speed S --link-faults SPEC`` (the
plant and the proxy as processes of their own) and reads what came out: the flight's
status and message, the formation RMS (worst follower axis) and the minimum separation of the
log, the proxy's counters, the mission-time holds, the companion's warnings, and from the
.tlogs whether every vehicle ended disarmed on the ground and none was disarmed in the air.

    python tools/fault_table.py --speed 0.5          # every row (about 3.5 min each)
    python tools/fault_table.py --only loss --only outage --speed 1
    python tools/fault_table.py --markdown runs/fault-table/results.json   # the table again

Fault times and durations are vehicle time (the proxy scales them by --speed); outage and
reboot times count from the proxy's start, just before the companion's pre-flight (~5-8 s):
40 s is mid-coverage.  Half real time (--speed 0.5) leaves the paced companion and plant
room on a shared 2-core machine: a neighbour's load then does not add stalls of its own.
Results: runs/fault-table/<row>/ and runs/fault-table/results.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / "field160.yaml"
OUT = ROOT / "runs" / "fault-table"

# (group, row name, fault spec, extra CLI arguments)
ROWS: list[tuple[str, str, str, tuple[str, ...]]] = [
    ("none", "no faults", "seed=1", ()),
    ("loss", "loss 5 %", "loss=5,seed=1", ()),
    ("loss", "loss 20 %", "loss=20,seed=1", ()),
    ("loss", "loss 20 %, command_retries 10", "loss=20,seed=1", ("RETRIES10",)),
    ("loss", "loss 40 %, command_retries 10", "loss=40,seed=1", ("RETRIES10",)),
    ("latency", "latency 10 + jitter 10 ms", "latency=10,jitter=10,seed=1", ()),
    ("latency", "latency 20 + jitter 20 ms", "latency=20,jitter=20,seed=1", ()),
    ("latency", "latency 50 + jitter 50 ms", "latency=50,jitter=50,seed=1", ()),
    ("reorder", "reorder 5 %", "reorder=5,seed=1", ()),
    ("reorder", "reorder 20 %", "reorder=20,seed=1", ()),
    ("dup", "duplicate 10 %", "dup=10,seed=1", ()),
    ("dup", "duplicate 50 %", "dup=50,seed=1", ()),
    ("burst", "bursts 0.5 s every ~10 s", "burst=10/0.5,seed=1", ()),
    ("burst", "bursts 1.5 s every ~10 s", "burst=10/1.5,seed=1", ()),
    ("oneway", "telemetry loss 50 % (down)", "down.loss=50,seed=1", ()),
    ("oneway", "command loss 50 % (up)", "up.loss=50,seed=1", ()),
    ("outage", "outage 0.5 s at 40 s", "outage=40+0.5,seed=1", ()),
    ("outage", "outage 1.5 s at 40 s", "outage=40+1.5,seed=1", ()),
    ("outage", "outage 5 s at 40 s", "outage=40+5,seed=1", ()),
    ("reboot", "reboot uav2, silent 0.5 s", "reboot=40@1/0.5,seed=1", ()),
    ("reboot", "reboot uav1 (leader), silent 0.5 s", "reboot=40@0/0.5,seed=1", ()),
    ("reboot", "reboot uav2, silent 2 s", "reboot=40@1/2,seed=1", ()),
    ("signed", "signed: loss 5 % + jitter 10 ms", "loss=5,jitter=10,seed=1", ("SIGNED",)),
    ("signed", "signed: duplicate 10 %", "dup=10,seed=1", ("SIGNED",)),
    ("signed", "signed: reorder 5 %", "reorder=5,seed=1", ("SIGNED",)),
]

_ALWAYS = ("offboard-loss action is not Land",)      # a field160 parameter note, every run


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-").replace("--", "-")


def _proxy_lost(lf: dict | None) -> str:
    if not lf:
        return ""
    out = []
    for d in ("up", "down"):
        rec = lost = 0
        for key, st in lf["proxy"].items():
            if key.endswith("." + d):
                rec += st.get("received", 0)
                lost += sum(n for k, n in st.items() if k.startswith("lost_"))
        out.append(f"{d} {100.0 * lost / max(rec, 1):.1f} %")
    return ", ".join(out)


def run_row(group: str, name: str, spec: str, extra: tuple[str, ...], speed: float,
            key_file: Path) -> dict:
    """Fly one row (fault ``spec``, ``extra`` flags) into a directory of its own; return its row."""
    out = OUT / _slug(name)
    mission = MISSION
    if "RETRIES10" in extra:        # the mission's remedy for a lossy link: more retries
        import yaml

        doc = yaml.safe_load(MISSION.read_text())
        doc["transport"]["command_retries"] = 10
        mission = OUT / "field160-retries10.yaml"
        mission.write_text(yaml.safe_dump(doc, sort_keys=False))
    args = [sys.executable, "-m", "companion.cli", "fly", str(mission), "--sitl",
            "--speed", f"{speed:g}", "--link-faults", spec, "--quiet", "--no-plots",
            "--out", str(out)]
    if "SIGNED" in extra:
        args += ["--signing-key-file", str(key_file)]
    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    for _attempt in range(3):
        proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=1800,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
        # another process took a UDP port between our probe and the plant's bind: again
        if "Address already in use" not in proc.stderr:
            break
    wall = time.monotonic() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "console.txt").write_text(proc.stdout + "\n--- stderr ---\n" + proc.stderr)
    # the machine's 1-min load average before and after (2 shared cores: a busy neighbour
    # starves the paced companion, which shows as mission-time holds)
    (out / "run.json").write_text(json.dumps({"exit_code": proc.returncode,
                                              "wall_s": round(wall, 1), "command": args,
                                              "load_before": load0,
                                              "load_after": os.getloadavg()[0]}))
    return read_row(group, name, spec, extra, speed)


def read_row(group: str, name: str, spec: str, extra: tuple[str, ...], speed: float) -> dict:
    """Read the table row of a run directory (also what ``--reparse`` rebuilds)."""
    out = OUT / _slug(name)
    meta = json.loads((out / "run.json").read_text()) if (out / "run.json").exists() else {}
    console = (out / "console.txt").read_text() if (out / "console.txt").exists() else ""
    stdout = console.split("\n--- stderr ---\n", 1)[0]
    row = {"group": group, "name": name, "spec": spec, "signed": "SIGNED" in extra,
           "speed": speed, "exit_code": meta.get("exit_code"), "wall_s": meta.get("wall_s"),
           "load": (meta.get("load_before"), meta.get("load_after"))}
    warnings = sorted({ln.split("warning: ", 1)[1] for ln in stdout.splitlines()
                       if "warning: " in ln and not any(a in ln for a in _ALWAYS)})
    from companion.report.vehicle_end_states import vehicle_end_states

    ends = vehicle_end_states(out)
    ended_ok, detail, ever_armed = ends.safe, ends.detail, ends.ever_armed
    row["ever_armed"] = ever_armed
    try:
        s = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        # no control tick flown (refused before take-off): only the console says why
        first = next((ln for ln in stdout.splitlines() if ln.startswith("flight: ")), "")
        status, _, message = first[len("flight: "):].partition(": ")
        lf_line = next((ln for ln in stdout.splitlines() if ln.startswith("link faults")), "")
        row.update(status=status or "NO OUTPUT", message=message or console[-300:],
                   warnings=warnings, vehicles_safe=ended_ok, safety_detail=detail,
                   proxy_lost=lf_line.split("): ", 1)[-1])
        return row
    m = s.get("metrics", {})
    # None when no follower has a finite RMS: the metric starts after the transient (10 s),
    # a flight that landed before has none (it used to show as a perfect 0.000 m)
    worst = None
    for vid, axes in (m.get("formation") or {}).items():
        if vid not in (m.get("follower_ids") or []):
            continue                        # the leader is judged by its tracking error
        for st in axes.values():
            rms = st.get("rms_m")
            if rms is not None and math.isfinite(float(rms)):
                worst = max(worst or 0.0, float(rms))
    holds = s.get("mission_holds", {})
    checks = s.get("checks", [])
    plant = (s.get("signing") or {}).get("plant") or {}
    row.update(
        status=s.get("flight_status"), message=s.get("flight_message"),
        mission_time_s=s.get("mission_time_s"),
        checks_passed=sum(c["passed"] for c in checks), checks=len(checks),
        worst_formation_rms_m=worst, min_separation_m=m.get("min_separation_m"),
        holds=holds.get("count", 0), held_s=holds.get("total_s", 0.0),
        largest_hold=holds.get("largest_reason"), warnings=warnings,
        proxy_lost=_proxy_lost(s.get("link_faults")), vehicles_safe=ended_ok,
        safety_detail=detail, link_faults=s.get("link_faults"),
        plant_signing_rejects={k: n for k, n in plant.items() if "rejected" in k},
        clock=s.get("vehicle_clock"))
    return row


def _outcome(r: dict) -> str:
    st = r.get("status")
    if st in ("REJECTED", "PREFLIGHT_FAILED") and "checks" not in r:
        return f"refused before take-off ({st})"
    if st == "COMPLETED":
        return "completed" + (f", held {r['held_s']:.1f} s" if r.get("held_s", 0) >= 0.05 else "")
    if st in ("LINK_LOST", "PX4_FAILSAFE", "SAFETY_LANDED"):
        return f"landed ({st})"
    return str(st)


def _logged(r: dict) -> str:
    bits = []
    if r.get("status") != "COMPLETED" and r.get("message"):
        bits.append(r["message"][:140])
    if r.get("holds"):
        bits.append(f"{r['holds']} mission-time hold(s), largest: {r.get('largest_hold')}")
    bits += [w[:100] for w in r.get("warnings", [])[:2]]
    rej = r.get("plant_signing_rejects")
    if rej:
        bits.append("plant rejected " + ", ".join(f"{n} {k.replace('signing_rejected_', '')}"
                                                  for k, n in rej.items()))
    if r.get("clock") and r["clock"].get("resyncs"):
        bits.append(f"vehicle clock resynced {r['clock']['resyncs']}x")
    return "; ".join(bits) or "-"


def _rms(value) -> str:
    if value is None:
        return "- (landed before the 10 s transient ended)"
    return f"{float(value):.3f} m"


def markdown(rows: list[dict]) -> str:
    """Format the rows as the Markdown table of docs/reliability.md."""
    head = ("| fault (spec) | outcome | checks | formation RMS (worst axis) | min separation | "
            "lost by the proxy | all disarmed on the ground | what the companion logged |\n"
            "|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in rows:
        safe = 'yes' if r.get('vehicles_safe') else 'NO: ' + str(r.get('safety_detail'))
        if "checks" not in r:
            logged = "; ".join([r.get("message", "")[:140]] + [w[:100] for w in
                                                             r.get("warnings", [])[:1]])
            lines.append(f"| {r['name']} (`{r['spec']}`) | {_outcome(r)} | - | - | - | "
                         f"{r.get('proxy_lost', '')} | {safe}"
                         f"{'' if r.get('ever_armed') else ' (never armed)'} | "
                         f"{logged.replace('|', '/')} |")
            continue
        lines.append(
            f"| {r['name']} (`{r['spec']}`) | {_outcome(r)} | {r['checks_passed']}/{r['checks']} "
            f"| {_rms(r.get('worst_formation_rms_m'))} | {r['min_separation_m']:.2f} m | "
            f"{r['proxy_lost']} | {'yes' if r['vehicles_safe'] else 'NO: ' + r['safety_detail']} "
            f"| {_logged(r).replace('|', '/')} |")
    return head + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run ``python -m tools.fault_table``: fly the chosen rows and print the table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--speed", type=float, default=1.0)
    p.add_argument("--only", action="append", default=None,
                   help="run only these groups: " + ", ".join(sorted({r[0] for r in ROWS})))
    p.add_argument("--row", action="append", default=None, metavar="NAME",
                   help="run only the rows with these names (repeatable; the others of "
                        "results.json are kept)")
    p.add_argument("--markdown", type=Path, default=None, metavar="RESULTS_JSON",
                   help="print the table of an earlier run and exit")
    p.add_argument("--reparse", action="store_true",
                   help="rebuild results.json from the run directories (no flights)")
    args = p.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads(args.markdown.read_text())["rows"]))
        return 0
    if args.reparse:
        rows = [read_row(g, n, sp, ex, args.speed) for g, n, sp, ex in ROWS
                if (OUT / _slug(n) / "console.txt").exists()
                and (not args.only or g in args.only)]
        (OUT / "results.json").write_text(json.dumps({"speed": args.speed, "rows": rows},
                                                     indent=1, default=str))
        print(markdown(rows))
        return 0
    OUT.mkdir(parents=True, exist_ok=True)
    key_file = OUT / "signing.key"
    if not key_file.exists():
        sys.path.insert(0, str(ROOT))
        from companion.transport.signing import write_signing_key
        write_signing_key(key_file)
    rows = []
    for group, name, spec, extra in ROWS:
        if args.only and group not in args.only:
            continue
        if args.row and name not in args.row:
            if (OUT / _slug(name) / "console.txt").exists():
                rows.append(read_row(group, name, spec, extra, args.speed))   # kept as it was
            continue
        print(f"[{time.strftime('%H:%M:%S')}] {name}: {spec}", flush=True)
        r = run_row(group, name, spec, extra, args.speed, key_file)
        print(f"    -> {_outcome(r)}  ({r['wall_s']} s wall)", flush=True)
        rows.append(r)
        (OUT / "results.json").write_text(json.dumps(
            {"speed": args.speed, "command": " ".join(["python", "tools/fault_table.py"]
                                                      + (argv or sys.argv[1:])),
             "rows": rows}, indent=1, default=str))
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
