"""Run report: per-tick log schema and recorder, metrics from the log, paper-style plots.

Public API::

    TickLog, COLUMNS, COL, GROUPS, PHASES, PHASE_CODE          (companion.report.log)
    MissionInfo, mission_info_from_mission   (companion.report.info; obstacles: companion.obstacle)
    compute_metrics, check_requirements, compare_runs, ...     (companion.report.metrics)
    write_all_plots                                            (companion.report.plots)
    SimProgress, print_metrics_table                           (companion.report.console)

``plots`` and ``console`` import matplotlib / rich lazily (import them explicitly).
"""

from companion.report.info import MissionInfo, mission_info_from_mission
from companion.report.log import COL, COLUMN_NAMES, COLUMNS, GROUPS, PHASE_CODE, PHASES, TickLog
from companion.report.metrics import (
                                      Check,
                                      Comparison,
                                      Metrics,
                                      Thresholds,
                                      check_requirements,
                                      compare_runs,
                                      compute_metrics,
)

__all__ = [
    "COL", "COLUMN_NAMES", "COLUMNS", "GROUPS", "PHASE_CODE", "PHASES", "TickLog",
    "MissionInfo", "mission_info_from_mission",
    "Check", "Comparison", "Metrics", "Thresholds", "check_requirements", "compare_runs",
    "compute_metrics",
]
