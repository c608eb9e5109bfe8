"""Plots: every paper figure is written as a non-empty PNG with the expected name."""

from __future__ import annotations

import numpy as np

from companion.report.plots import FIGURE_NAMES, write_all_plots
from _report_fixtures import _info, _synthetic

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_that_write_all_plots_writes_every_figure_as_png(tmp_path):
    arrays = _synthetic()
    arrays["torque_cmd_x_n_m"] = np.zeros_like(arrays["t_s"])  # exercise the torque branch
    paths = write_all_plots(arrays, _info(takeoff_end_s=5.0), tmp_path / "plots", dpi=40,
                            max_points=300)
    assert [p.name for p in paths] == list(FIGURE_NAMES)
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 2000, p.name


def test_that_paper_figures_4_to_11_are_all_present():
    for k in range(4, 12):
        assert any(n.startswith(f"fig{k:02d}_") for n in FIGURE_NAMES)
    assert "coverage_map.png" in FIGURE_NAMES
