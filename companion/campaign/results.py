"""The campaign's result file: one CSV row per finished flight, appended as flights finish.

Restartable: a row is written whole and flushed when its flight ends, so after an
interruption the file holds every finished flight (a torn last line is cut off on reopen)
and `ResultsFile.done_ids` tells the runner which flights not to fly again.  The file's
first line names the campaign digest; a different campaign refuses to append to it.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any

from companion.errors import CompanionError
from companion.exit_codes import EXIT_USAGE

COLUMNS = (
    "flight_id", "controller", "index", "flight_seed", "duration_limit_s",
    "wind_scale", "turbulence_scale", "gust_scale", "mass_factor", "estimator",
    "estimator_scale", "setpoint_delay_s", "heading_spread_deg", "rotor_loss",
    "rotor_loss_vehicle", "rotor_loss_motor",
    "all_passed", "safety_failed", "checks_passed", "n_checks", "failed_checks",
    "mission_completed", "formation_rms_worst_m", "formation_rms_mean_m", "leader_rms_m",
    "leader_max_m", "min_separation_m", "min_clearance_m", "coverage_pct", "max_tilt_deg",
    "tilt_clamp_time_s", "max_motor_thrust_n", "thrust_saturation_time_s", "sim_time_s",
    "wall_s", "error")
#: more columns of a `--sitl` campaign: what the plant process reported it flew
SITL_COLUMNS = ("sitl", "mission_start_plant_s", "plant_mass_kg", "plant_motor_efficiency_min",
                "plant_wind_rows", "plant_wind_force_rms_n", "plant_setpoint_delay_ticks",
                "plant_estimator", "plant_lockstep_timeouts")
_DIGEST_PREFIX = "# campaign "


class CampaignMismatch(CompanionError):
    """The output directory's results file belongs to another campaign (digest differs)."""

    exit_code = EXIT_USAGE           # the output directory holds another campaign


class ResultsFile:
    """The campaign's CSV of flight results, appended one row per flight, resumable.

    The first line carries the campaign digest; ``done_ids`` holds the flights already in it.
    """

    def __init__(self, path: Path, digest: str, columns: tuple[str, ...] = COLUMNS) -> None:
        self.path = Path(path)
        self.digest = digest
        self.columns = columns
        self.done_ids: set[str] = set()
        if self.path.exists() and self.path.stat().st_size > 0:
            self._reopen()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("w", newline="") as f:
                f.write(f"{_DIGEST_PREFIX}{digest}\n")
                f.write(_line(dict(zip(columns, columns)), columns))

    def _reopen(self) -> None:
        data = self.path.read_bytes()
        first = data.split(b"\n", 1)[0].decode()
        if first != f"{_DIGEST_PREFIX}{self.digest}":
            raise CampaignMismatch(f"{self.path} holds results of another campaign ({first!r}, "
                                   f"this one is {self.digest}): choose another --out")
        if not data.endswith(b"\n"):             # torn last row of an interrupted run
            data = data[:data.rfind(b"\n") + 1]
            self.path.write_bytes(data)
        # rows go on in the file's own columns (a file of an older version of this table)
        lines = [ln for ln in data.decode().splitlines() if not ln.startswith("#")]
        if lines:
            self.columns = tuple(next(csv.reader(lines[:1])))
        for row in read_rows(self.path):
            self.done_ids.add(row["flight_id"])

    def append(self, row: dict[str, Any]) -> None:
        """Append one flight's row and flush it, so an interrupted campaign keeps it."""
        with self.path.open("a", newline="") as f:
            f.write(_line(row, self.columns))
            f.flush()
        self.done_ids.add(str(row["flight_id"]))


def _line(row: dict[str, Any], columns: tuple[str, ...]) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerow([_fmt(row.get(c, "")) for c in columns])
    return buf.getvalue().replace("\r\n", "\n")


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Rows with numbers as floats and booleans as bool."""
    lines = [ln for ln in Path(path).read_text().splitlines() if not ln.startswith("#")]
    out = []
    for r in csv.DictReader(lines):
        row: dict[str, Any] = {}
        for k, v in r.items():
            if v in ("True", "False"):
                row[k] = v == "True"
            else:
                try:
                    row[k] = float(v) if k not in ("flight_id", "controller", "estimator",
                                                   "failed_checks", "error",
                                                   "rotor_loss_vehicle", "plant_estimator") else v
                except ValueError:
                    row[k] = v
        out.append(row)
    return out
