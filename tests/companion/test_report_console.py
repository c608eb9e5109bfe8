"""Console helpers degrade to plain text when the stream is not a terminal."""

from __future__ import annotations

import io
import time

from companion.report.console import SimProgress, print_metrics_table
from companion.report.metrics import check_requirements, compute_metrics

from _report_fixtures import _info, _synthetic


def test_that_metrics_table_is_plain_text_off_a_tty_and_reports_failures():
    m = compute_metrics(_synthetic(), _info())
    checks = check_requirements(m)
    buf = io.StringIO()
    ok = print_metrics_table(m, checks, file=buf)
    text = buf.getvalue()
    assert not ok
    assert "formation_rms[uav2.x]" in text and "FAIL" in text and "PASS" in text
    assert "\x1b[" not in text  # no ANSI escapes in CI logs
    assert "requirements: FAILED" in text


def test_that_progress_prints_a_final_plain_line_with_the_speed_factor():
    buf = io.StringIO()
    with SimProgress(10.0, label="unit", file=buf) as prog:
        for k in range(101):
            prog.update(0.1 * k)
    last = buf.getvalue().strip().splitlines()[-1]
    assert last.startswith("unit: sim 10.0/10.0 s") and "real time done" in last
    assert prog.speed_factor > 1.0


def test_that_the_speed_factor_does_not_count_the_wall_time_before_the_first_update():
    """A cold `companion sim` compiles its loop after entering the progress display; that
    time is not simulation and must not dilute the speed (it did: x1.5 slower than the
    final line)."""
    wait_s = 0.25
    with SimProgress(10.0, label="unit", file=io.StringIO()) as prog:
        time.sleep(wait_s)
        for k in range(101):
            prog.update(0.1 * k)
    # counted from __enter__ the factor could be at most 10 s / 0.25 s
    assert prog.speed_factor > 10.0 / wait_s
    assert prog.wall_s >= wait_s
