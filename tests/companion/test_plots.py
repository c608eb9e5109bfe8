"""Plots: every paper figure is written as a PNG of its figure's size, numbered as its file,
and draws the logged data (checked on the matplotlib objects each figure was saved from, and
on the pixels of the file)."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.image import AxesImage, imread

from companion.report.plots import write_all_plots

from _report_fixtures import IDS, T_END, _info, _synthetic

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DPI = 40


@pytest.fixture(scope="module")
def drawn(tmp_path_factory):
    """(log arrays, written paths, {file name: the Figure saved to it})."""
    arrays = _synthetic()
    arrays["torque_cmd_x_n_m"] = np.zeros_like(arrays["t_s"])  # exercise the torque branch
    arrays["k1_x"] = 2.0 + 0.01 * arrays["t_s"]                 # a gain that grows
    figs: dict[str, Figure] = {}
    original = Figure.savefig

    def spy(self, fname, *args, **kwargs):
        figs[Path(fname).name] = self
        return original(self, fname, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Figure, "savefig", spy)
        paths = write_all_plots(arrays, _info(takeoff_end_s=5.0),
                                tmp_path_factory.mktemp("plots"), dpi=DPI, max_points=300)
    return arrays, paths, figs


def _column(arrays, vid: str, col: str) -> dict[float, float]:
    sel = arrays["vehicle"] == vid
    return dict(zip(np.asarray(arrays["t_s"])[sel].tolist(),
                    np.asarray(arrays[col], float)[sel].tolist()))


def _line(ax, label: str):
    found = [ln for ln in ax.get_lines() if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ln in ax.get_lines()])
    return found[0]


def _assert_draws(line, logged: dict[float, float], scale: float = 1.0) -> None:
    """Every point of the line is a logged sample, and the line spans the whole log."""
    t, y = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
    assert t.size >= 100
    assert t[0] == min(logged) and t[-1] >= max(logged) - 0.2
    np.testing.assert_allclose(y, [logged[v] * scale for v in t.tolist()], rtol=0, atol=1e-12)


def _data_artists(fig: Figure) -> list:
    """The labelled lines (vehicles, references, boundary) and images of a figure."""
    return [a for ax in fig.axes for a in [*ax.get_lines(), *ax.get_images()]
            if not a.get_label().startswith("_")]


def test_that_every_figure_is_a_png_of_its_figure_size_with_the_data_in_its_pixels(drawn):
    _, paths, figs = drawn
    assert sorted(p.name for p in paths) == sorted(figs)
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC, p.name
        width, height = struct.unpack(">II", data[16:24])            # IHDR
        fig = figs[p.name]
        w_in, h_in = fig.get_size_inches()
        assert (width, height) == (round(w_in * DPI), round(h_in * DPI)), p.name
        written = imread(p)[..., :3]
        assert 0.02 < np.any(written < 0.9, axis=-1).mean() < 0.9, p.name   # not blank
        # the same figure without its data lines and images: the pixels they drew differ
        artists = _data_artists(fig)
        for a in artists:
            a.set_visible(False)
        buf = io.BytesIO()
        fig.canvas.print_figure(buf, format="png", dpi=DPI)
        for a in artists:
            a.set_visible(True)
        bare = imread(io.BytesIO(buf.getvalue()))[..., :3]
        assert bare.shape == written.shape, p.name
        assert np.any(np.abs(written - bare) > 0.1, axis=-1).mean() > 0.003, p.name


def test_that_figures_4_to_11_are_written_under_their_paper_numbers(drawn):
    _, paths, figs = drawn
    for k in range(4, 12):
        names = [p.name for p in paths if p.name.startswith(f"fig{k:02d}_")]
        assert len(names) == 1, (k, names)
        assert figs[names[0]].get_suptitle().startswith(f"Fig. {k} "), names[0]
    cover = figs["coverage_map.png"].axes[0].get_title()
    assert cover.startswith("Coverage: ") and "% of the sprayable field" in cover


def test_that_the_position_figure_draws_each_vehicle_and_its_reference(drawn):
    arrays, _, figs = drawn
    axes = figs["fig05_position.png"].axes
    assert len(axes) == 3
    for ax, a in zip(axes, "xyz"):
        for vid in IDS:
            _assert_draws(_line(ax, f"{vid} (leader)" if vid == "uav1" else vid),
                          _column(arrays, vid, f"pos_enu_{a}_m"))
            _assert_draws(_line(ax, f"{vid} reference"), _column(arrays, vid, f"ref_enu_{a}_m"))


def test_that_the_formation_figure_draws_the_known_errors(drawn):
    arrays, _, figs = drawn
    ax_x = figs["fig07_formation_error.png"].axes[0]
    uav2 = _line(ax_x, "uav2 e (eq. 11)")
    np.testing.assert_allclose(uav2.get_ydata(), 0.1, rtol=0, atol=1e-12)   # never settles
    _assert_draws(_line(ax_x, "uav3 e (eq. 11)"), _column(arrays, "uav3", "form_err_x_m"))
    leader = _line(ax_x, "uav1 tracking error")                        # leader: slot error
    assert np.allclose(leader.get_ydata(), 0.03)


def test_that_the_distance_figure_draws_the_known_separations(drawn):
    _, _, figs = drawn
    between, to_leader = figs["fig08_distances.png"].axes
    np.testing.assert_allclose(_line(between, "|uav2 - uav3|").get_ydata(), 3.0, atol=1e-12)
    np.testing.assert_allclose(_line(to_leader, "|uav1 - uav2|").get_ydata(),
                               np.hypot(1.0, 1.5), atol=1e-12)


def test_that_attitude_is_drawn_in_degrees_and_control_inputs_as_logged(drawn):
    arrays, _, figs = drawn
    roll = figs["fig09_attitude.png"].axes[0]
    _assert_draws(_line(roll, "uav2"), _column(arrays, "uav2", "roll_rad"), scale=180 / np.pi)
    thrust = figs["fig10_control_inputs.png"].axes[0]
    for vid in ("uav2", "uav3"):
        _assert_draws(_line(thrust, vid), _column(arrays, vid, "thrust_cmd_n"))
    gains_x = figs["fig11_adaptive_gains.png"].axes[0]
    _assert_draws(_line(gains_x, "uav1 k1"), _column(arrays, "uav1", "k1_x"))
    assert not [ln for ln in gains_x.get_lines() if ln.get_label().endswith("k2")]   # all NaN


def test_that_the_3d_flight_draws_the_tracks_in_3d(drawn):
    arrays, _, figs = drawn
    ax = figs["fig04_3d_flight.png"].axes[0]
    x, y, z = _line(ax, "uav3").get_data_3d()
    logged = {c: _column(arrays, "uav3", f"pos_enu_{c}_m") for c in "xyz"}
    t = sorted(logged["x"])[::2]                                        # decimated: stride 2
    np.testing.assert_allclose(x, [logged["x"][v] for v in t])
    np.testing.assert_allclose(z, [logged["z"][v] for v in t])
    assert max(z) == pytest.approx(2.0)


def test_that_the_coverage_map_marks_the_sprayed_strip_and_the_missed_edges(drawn):
    _, _, figs = drawn
    ax = figs["coverage_map.png"].axes[0]
    (image,) = [im for im in ax.get_children() if isinstance(im, AxesImage)]
    img = np.asarray(image.get_array(), float)
    x0, x1, y0, y1 = image.get_extent()
    ny, nx = img.shape

    def cell(x: float, y: float) -> float:
        return img[int((y - y0) / (y1 - y0) * ny), int((x - x0) / (x1 - x0) * nx)]

    # the three tracks (y = 0, +-1.5, 1 m swath) spray y in [-2, 2] while x is in the field
    # during coverage (leader x from 5 to 30 m); the field reaches y = +-3
    assert cell(15.0, 0.0) == 1.0 and cell(15.0, 1.5) == 1.0 and cell(15.0, -1.9) == 1.0
    assert cell(15.0, 2.8) == 0.0 and cell(15.0, -2.8) == 0.0
    sprayed = np.nanmean(img[np.isin(img, (0.0, 1.0))] == 1.0)
    assert 0.3 < sprayed < 0.9
    assert f"{100 * sprayed:.2f} %" in ax.get_title()
    assert T_END > 30.0


def test_that_the_formation_figure_draws_the_errors_recomputed_from_the_states(tmp_path):
    """Fig. 7 trusts nothing the controller says about itself: with the law's own form_err /
    slot_err columns replaced by garbage, it draws the same lines (the eq. 11 and tracking
    errors recomputed from pos - ref, as the metrics do); the old figure drew the garbage."""
    arrays = _synthetic()
    garbage = dict(arrays)
    rng = np.random.default_rng(7)
    for a in "xyz":
        for pre in ("form_err", "slot_err"):
            garbage[f"{pre}_{a}_m"] = rng.normal(5.0, 3.0, arrays["t_s"].size)
    drawn_lines = []
    for k, logged in enumerate((arrays, garbage)):
        figs: dict[str, Figure] = {}
        original = Figure.savefig

        def spy(self, fname, *args, _figs=figs, _orig=original, **kwargs):
            _figs[Path(fname).name] = self
            return _orig(self, fname, *args, **kwargs)

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(Figure, "savefig", spy)
            write_all_plots(logged, _info(takeoff_end_s=5.0), tmp_path / str(k), dpi=DPI,
                            max_points=300)
        drawn_lines.append({(i, ln.get_label()): np.asarray(ln.get_ydata(), float)
                            for i, ax in enumerate(figs["fig07_formation_error.png"].axes)
                            for ln in ax.get_lines() if not ln.get_label().startswith("_")})
    clean, from_garbage = drawn_lines
    assert sorted(clean) == sorted(from_garbage) and len(clean) == 9   # 3 vehicles x 3 axes
    for key, y in clean.items():
        np.testing.assert_array_equal(from_garbage[key], y, err_msg=str(key))
    np.testing.assert_allclose(clean[(1, "uav1 tracking error")], 0.04, rtol=0, atol=1e-12)
    assert np.all(np.abs(from_garbage[(0, "uav2 e (eq. 11)")] - 0.1) < 1e-12)
