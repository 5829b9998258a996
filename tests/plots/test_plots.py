"""Figures and animations (issue 12, points 12-15, and issue 8's basin plot): what a reader
must be able to see is on the figure, measured on the drawn artists."""

import math
import re
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.collections import PathCollection, QuadMesh

from sipctl import plots, sweeps
from sipctl.errors import OutputError
from sipctl.paper.figures import FIG3_K, FIG3_KP
from sipctl.params import PhysicalParams
from sipctl.presets import q_sv, table1_starts
from sipctl.settings import run
from tests.helpers import assert_one_line_error, sipctl

P = PhysicalParams()


@pytest.fixture(scope="module")
def table1_2():
    """Table I test 2 (from q_sv, k = 1) for 2 s: the start transient and what follows."""
    return run({"scenario": "table1-2", "t_final": 2.0})[1]


@pytest.fixture(scope="module")
def table1_1():
    """Table I test 1 (from [pi/4, -pi/4]) to 20 s: it settles (at about 17 s)."""
    return run({"scenario": "table1-1", "t_final": 20.0})[1]


def drawn(fig):
    fig.canvas.draw()
    return fig


def overlaps(a, b) -> bool:
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


# --- point 15: time plots and shapes --------------------------------------------------------------


def test_time_plot_has_a_panel_for_the_start_transient(table1_2):
    fig = drawn(plots.trajectory_figure(table1_2, "time"))
    axes = fig.axes
    zoom = [ax for ax in axes if ax.get_xlim() == pytest.approx((0.0, plots.TRANSIENT_S))]
    whole = [ax for ax in axes if ax.get_xlim() == pytest.approx((0.0, 2.0))]
    assert len(zoom) == 2 and len(whole) == 2  # angles and torque, each twice
    early = table1_2.t <= plots.TRANSIENT_S
    peak_q, peak_tau = np.max(np.abs(table1_2.q[early])), np.max(np.abs(table1_2.tau[early]))
    assert peak_tau > 600 and peak_q > 25  # the transient of the issue
    angles_zoom, tau_zoom = sorted(zoom, key=lambda ax: -ax.get_position().y0)
    assert angles_zoom.get_ylim()[1] >= peak_q and tau_zoom.get_ylim()[1] >= peak_tau  # in full
    angles_whole, tau_whole = sorted(whole, key=lambda ax: -ax.get_position().y0)
    assert tau_whole.get_ylim()[1] < peak_tau / 10  # the rest at its own scale, not the spike's
    assert angles_whole.get_ylim()[1] < peak_q
    assert not angles_whole.get_xlabel() and tau_whole.get_xlabel()  # x label once, under the ticks


def test_time_plot_marks_the_settling_time(table1_1):
    assert table1_1.reached
    fig = drawn(plots.trajectory_figure(table1_1, "time"))
    lines = [ln for ax in fig.axes for ln in ax.get_lines()
             if np.allclose(ln.get_xdata(), table1_1.settle_time)]
    assert len(lines) == 2  # on the angles and on the torque
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any(f"{table1_1.settle_time:.3g}" in t and "settled" in t for t in texts)


def test_shape_panels_do_not_spend_height_below_the_ground(table1_1):
    fig = drawn(plots.trajectory_figure(table1_1, "shape"))
    ax = fig.axes[0]
    assert ax.get_ylim()[0] > -0.1  # the backbone of test 1 never goes below y = 0


def test_shapes_in_between_follow_the_motion(table1_2):
    idx = plots.motion_samples(table1_2.t, table1_2.q, 14)
    assert idx[0] == 0 and idx[-1] == len(table1_2.t) - 1
    assert np.sum(table1_2.t[idx] <= 0.2) >= 3  # not all in the slow part, as uniform time would


def test_titles_write_starts_as_the_axes_do():
    assert plots.math_label("[pi/4, -pi/4]") == r"$[\pi/4, {-}\pi/4]$"
    assert plots.math_label("[2*pi, -6*pi]") == r"$[2\pi, {-}6\pi]$"
    assert plots.math_label("q_sv") == r"$q_{sv}$"


# --- point 14: Fig. 3 ------------------------------------------------------------------------------


def test_fig3_labels_and_legend_cover_no_data():
    from sipctl.model import stability as analysis

    smap = analysis.stability_map(P, 10.0, FIG3_K, FIG3_KP)
    fig = drawn(plots.stability_figure(smap, [(1.0, 25.0, "Table I, k = 1"), (2.0, 1.0, "Table I, k = 2")]))
    ax = fig.axes[0]
    renderer = fig.canvas.get_renderer()
    points = ax.transData.transform(np.column_stack([smap.k, smap.K_P]))
    for text in ax.texts:
        box = text.get_window_extent(renderer)
        inside = ((points[:, 0] > box.x0) & (points[:, 0] < box.x1)
                  & (points[:, 1] > box.y0) & (points[:, 1] < box.y1))
        assert not inside.any(), f"a marker sits on {text.get_text()!r}"
    assert not overlaps(ax.get_legend().get_window_extent(renderer), ax.get_window_extent(renderer))


# --- point 13: the gain map ------------------------------------------------------------------------


def test_gain_map_is_an_image_with_the_exact_boundary_up_to_its_asymptote():
    gm = sweeps.gains(np.linspace(0.5, 5, 60), np.linspace(0, 40, 60))
    fig = drawn(plots.gain_map_figure(gm))
    ax = fig.axes[0]
    assert any(isinstance(c, QuadMesh) for c in ax.collections)
    assert not any(isinstance(c, PathCollection) and len(c.get_offsets()) > 100 for c in ax.collections)
    (boundary,) = [ln for ln in ax.get_lines() if "exact boundary" in ln.get_label()]
    k, kp = boundary.get_xdata(), boundary.get_ydata()
    k_min = P.m * P.g * P.l / 10
    assert gm.k_min == pytest.approx(k_min)
    assert np.nanmax(kp) > ax.get_ylim()[1]  # climbs out of the top: the asymptote is drawn
    assert np.nanmin(k[np.isfinite(kp)]) - k_min < 1e-4
    mgl = P.m * P.g * P.l  # the closed form of the README (derive/stability.py), K_B = 10
    closed = (120 * k**2 - 92 * k * mgl + 3 * mgl**2) / (24 * 10.0 * (mgl - 10 * k))
    ok = np.isfinite(kp)
    np.testing.assert_allclose(kp[ok], closed[ok], rtol=1e-9)
    assert np.all(k[~ok] <= k_min)


# --- issue 8: the basin plot ------------------------------------------------------------------------


def basin_result(th0_range=(-2 * math.pi, 2 * math.pi), th1_range=(-6 * math.pi, 6 * math.pi)):
    """A 6 x 5 basin with every kind of cell, built by hand (the figure, not the sweep, is tested)."""
    n0, n1 = 6, 5
    status = np.ones((n0, n1), dtype=np.int8)
    reached = np.ones((n0, n1), dtype=bool)
    reached[0, :3] = False  # three completed runs that never settled
    status[1, 0], status[1, 1] = 2, 3  # one diverged, one failed
    reached[1, :2] = False
    status[5, 4] = 0  # not run yet
    reached[5, 4] = False
    ttr = np.where(reached, np.linspace(1, 30, n0 * n1).reshape(n0, n1), np.nan)
    meta = {"sweep": "basin", "controller": "ida_pbc", "gains": [10.0, 25.0, 1.0], "params": P.to_dict(),
            "grid": [n0, n1], "q_d": [0.0, 0.0], "t_final": 60.0, "tol": 0.05}
    return sweeps.BasinResult(th0=np.linspace(*th0_range, n0), th1=np.linspace(*th1_range, n1),
                              reached=reached, time_to_reach=ttr, peak_torque=np.ones((n0, n1)),
                              final_error=np.zeros((n0, n1)), status=status, meta=meta)


def test_basin_plot_marks_unsettled_failed_and_paper_starts():
    fig = drawn(plots.basin_figure(basin_result(), starts=table1_starts(P)))  # what the CLI marks
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "not settled by 60 s (3)" in labels and "diverged or failed (2)" in labels
    assert "not run yet (1)" in labels
    starts = {ln.get_label(): (ln.get_xdata()[0], ln.get_ydata()[0]) for ln in ax.get_lines()
              if ln.get_label().startswith("Table I start")}
    assert len(starts) == 3
    sv = q_sv(P)
    assert sv == pytest.approx((-6.1875, 6.8720), abs=1e-3)
    assert sv in [pytest.approx(v) for v in starts.values()]
    assert (2 * math.pi, -6 * math.pi) in [pytest.approx(v) for v in starts.values()]
    # cells are centred on the starts: the image spans half a cell beyond the first and last
    assert ax.images[0].get_extent()[0] == pytest.approx(-2 * math.pi - 0.4 * math.pi)


def test_basin_plot_marks_only_starts_inside_its_range():
    fig = drawn(plots.basin_figure(basin_result((-1.0, 1.0), (-2.0, 2.0)), starts=table1_starts(P)))
    labels = [ln.get_label() for ln in fig.axes[0].get_lines()]
    assert [lb for lb in labels if lb.startswith("Table I start")] == [r"Table I start $[\pi/4, {-}\pi/4]$"]


# --- point 12: animations ---------------------------------------------------------------------------


def test_the_start_transient_gets_frames():
    traj = run({"scenario": "table1-2", "t_final": 60.0})[1]
    idx = plots.motion_samples(traj.t, traj.q, 200, distinct=False)
    assert len(idx) == 200
    assert np.sum(traj.t[idx] <= 0.05) >= 20  # uniform frames over 60 s would give it none
    assert np.all(np.diff(traj.t[idx]) >= 0)


def test_animation_gif(tmp_path, table1_2):
    from PIL import Image

    path = plots.animate(table1_2, tmp_path / "a.gif", max_frames=60, max_hold=2)
    assert path.read_bytes()[:3] == b"GIF"
    with Image.open(path) as gif:
        durations = []
        for i in range(gif.n_frames):
            gif.seek(i)
            durations.append(gif.info["duration"])
    assert max(durations) <= 2 * 50  # a sample is held for at most 2 frames of 50 ms


@pytest.mark.skipif(not plots.ffmpeg_available(), reason="ffmpeg is not installed")
def test_animation_mp4_is_an_mp4(tmp_path, table1_2):
    path = plots.animate(table1_2, tmp_path / "a.mp4", max_frames=30)
    assert path.read_bytes()[4:8] == b"ftyp"  # an MP4 container, not a GIF under that name


def test_mp4_without_ffmpeg_names_gif(tmp_path, monkeypatch, table1_2):
    monkeypatch.setattr(plots.animation, "ffmpeg_available", lambda: False)
    with pytest.raises(OutputError, match=r"needs ffmpeg.*\.gif"):
        plots.animate(table1_2, tmp_path / "a.mp4")
    assert not (tmp_path / "a.mp4").exists()


def test_other_suffixes_are_refused_before_the_run(tmp_path):
    assert_one_line_error(sipctl("simulate", "--t-final", "1000", "--animate", tmp_path / "a.avi"),
                          "must end in .gif or .mp4")


def test_every_study_result_draws_its_own_figure(tmp_path):
    """`BasinResult` had no .plot() (issue 22, point 7): each result of a study draws the
    figure its command's --plot draws."""
    import sipctl
    from sipctl.sweeps import sampled

    results = [sipctl.sweep_basin(controller="pd", grid=(2, 2), t_final=0.5),
               sipctl.sweep_gains(grid=(3, 3)),
               sipctl.sweep_robustness(controller="pd", n=2, t_final=0.5),
               sipctl.sweep_budget(controllers=["pd"], tau_max=[1, 5], grid=(1, 2), t_final=0.5),
               sampled.delay_margin(["pd"], starts=[((0.5, -0.5), "a")], t_final=0.5, d_max=0.01,
                                    resolution=0.005),
               sampled.noise(["pd"], q0=(0.5, -0.5), n=2, t_final=0.5)]
    for res in results:
        fig = res.plot()
        assert fig.axes, type(res).__name__


# --- issue 22, point 9: figures drawn from more than the output samples ----------------------------


def test_the_transient_panel_is_drawn_from_fine_samples_whatever_dt_is(table1_2):
    """Figs. 4/5's 0.2 s panel: Table I test 2 rings at 25 Hz, which the 0.01 s output grid draws
    with four points a period; the panel draws the same integration every 0.5 ms."""
    fig = drawn(plots.trajectory_figure(table1_2, "time"))
    zoom = [ax for ax in fig.axes if ax.get_xlim() == pytest.approx((0.0, plots.TRANSIENT_S))]
    assert zoom
    for ax in zoom:
        for line in ax.get_lines():
            if len(line.get_xdata()) > 2:  # the signals, not the zero line
                assert len(line.get_xdata()) >= 0.2 / 5e-4, len(line.get_xdata())
    assert len(table1_2.t) == 201 and np.allclose(np.diff(table1_2.t), 0.01)  # the output grid unchanged


def test_sampling_the_transient_finely_does_not_change_the_run():
    coarse = run({"scenario": "table1-2", "t_final": 1.0})[1]
    fine = run({"scenario": "table1-2", "t_final": 1.0, "dt": 5e-4})[1]  # no extra samples needed here
    assert fine.transient is None and coarse.transient is not None
    at = np.searchsorted(fine.t, coarse.t)
    np.testing.assert_allclose(coarse.x, fine.x[at], rtol=0, atol=1e-12)  # the same steps, read off densely
    early = np.searchsorted(fine.t, coarse.transient.t)
    np.testing.assert_allclose(coarse.transient.x, fine.x[early], rtol=0, atol=1e-12)
    np.testing.assert_allclose(coarse.transient.tau, fine.tau[early], rtol=0, atol=1e-9)


def test_basin_cells_are_all_the_same_whole_number_of_pixels():
    """A 100 x 100 basin on some 560 pixels drew cells of 5 and 6 pixels in turn: bands of single
    cells came out a checkerboard. Every cell is now one block of equal size."""
    n = 100
    res = basin_result()
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    checker = (i + j) % 2 == 0
    res = sweeps.BasinResult(th0=np.linspace(-2 * math.pi, 2 * math.pi, n),
                             th1=np.linspace(-6 * math.pi, 6 * math.pi, n), reached=checker,
                             time_to_reach=np.where(checker, 5.0, np.nan),
                             peak_torque=np.ones((n, n)), final_error=np.zeros((n, n)),
                             status=np.ones((n, n), dtype=np.int8), meta={**res.meta, "grid": [n, n]})
    fig = drawn(plots.basin_figure(res))
    ax = fig.axes[0]
    box = ax.get_window_extent()
    rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    rows = int(fig.bbox.height) - np.array([box.y0 + 0.3 * box.height, box.y0 + 0.7 * box.height]).astype(int)
    for r in rows:
        line = rgb[r, int(np.ceil(box.x0)) + 2:int(box.x1) - 2]
        change = np.flatnonzero(np.any(line[1:] != line[:-1], axis=1)) + 1
        runs = np.diff(change)
        assert len(runs) > 80 and len(set(runs.tolist())) == 1, sorted(set(runs.tolist()))


LONG_TITLE = "table1-2 (K_B = 10, K_P = 25, K_V = 1): k = 1, q0 = [-6.188, 6.872], |tau| <= 20 N m"


@pytest.mark.parametrize("kind", ["shape", "time"])
def test_a_long_title_stays_inside_the_figure(table1_2, kind):
    fig = drawn(plots.trajectory_figure(table1_2, kind, LONG_TITLE))
    renderer = fig.canvas.get_renderer()
    titles = [t for t in [fig._suptitle, *(ax.title for ax in fig.axes)] if t is not None and t.get_text()]
    assert titles
    for text in titles:
        box, page = text.get_window_extent(renderer), fig.bbox
        assert page.x0 <= box.x0 and box.x1 <= page.x1 and box.y1 <= page.y1, (text.get_text(), box)
    assert " ".join(" ".join(t.get_text().split()) for t in titles).count("q0 = [-6.188, 6.872]") == 1


def unbraced_subscripts(text: str) -> list[str]:
    """Subscripts of more than one character inside ``$...$`` written without braces: ``$u_max$``
    draws ``u`` with a subscript ``m`` and ``ax`` after it."""
    return [m for math_part in re.findall(r"\$([^$]*)\$", text) for m in re.findall(r"_\w{2,}", math_part)]


def test_gain_names_with_underscores_are_not_drawn_as_subscripts(monkeypatch):
    law = SimpleNamespace(title="saturated PD",
                          gains=SimpleNamespace(to_dict=lambda: {"u_max": 2.0, "K_P": 4.0}))
    monkeypatch.setattr("sipctl.model.catalogue.controller", lambda name, gains: law)  # a law of one's own
    fig = drawn(plots.basin_figure(basin_result()))
    title = fig.axes[0].get_title()
    assert not unbraced_subscripts(title), title
    assert "u_max = 2" in title and "$K_P$ = 4" in title


def test_an_animation_is_wide_enough_for_slides_and_takes_a_size(tmp_path):
    from PIL import Image

    proc = sipctl("-q", "simulate", "--controller", "pd", "--t-final", "0.1", "--animate", tmp_path / "a.gif")
    assert proc.returncode == 0, proc.stderr
    assert Image.open(tmp_path / "a.gif").size[0] == 800  # was 360: a thumbnail on a slide
    proc = sipctl("-q", "simulate", "--controller", "pd", "--t-final", "0.1", "--animate", tmp_path / "b.gif",
                  "--size", "480")
    assert proc.returncode == 0, proc.stderr
    assert Image.open(tmp_path / "b.gif").size[0] == 480
    assert_one_line_error(sipctl("simulate", "--animate", tmp_path / "c.gif", "--size", "12"), "size")
    assert_one_line_error(sipctl("simulate", "--size", "480"), "--animate")
    assert not (tmp_path / "c.gif").exists()


def test_fig3_zooms_on_the_table1_star_that_sits_on_the_boundary():
    """Table I's k = 1, K_P = 25 is 0.019 N m right of the asymptote k_min = 0.981: on the
    figure's scale the star covers the boundary; an inset shows which side it is on."""
    from sipctl.model import stability as analysis
    from sipctl.paper.figures import table1_gains

    smap = analysis.stability_map(P, 10.0, FIG3_K, FIG3_KP)
    fig = drawn(plots.stability_figure(smap, table1_gains(10.0)))
    ax = fig.axes[0]
    insets = [c for c in ax.child_axes if c.get_xlim()[0] <= 1.0 <= c.get_xlim()[1]]
    assert len(insets) == 1
    ins = insets[0]
    lo, hi = ins.get_xlim()
    assert hi - lo < 0.2 and lo < smap.k_min < 1.0  # zoomed: the asymptote and the star apart
    star = ins.transData.transform((1.0, 25.0))
    asymptote = ins.transData.transform((smap.k_min, 25.0))
    assert star[0] - asymptote[0] > 30  # pixels between them (on the main axes: 3)
    assert ins.get_window_extent().width > 150


def test_a_saved_png_is_drawn_once_with_the_pixels_of_savefig(tmp_path, table1_2, monkeypatch):
    """``plots.save`` lays a figure out once and draws its PNG once (``savefig`` with a layout
    engine drew the whole figure twice, the first time only to lay it out): the same bytes as
    ``savefig``'s, and the figure keeps its layout engine (a second save lays it out again)."""
    from matplotlib.figure import Figure

    def figure():
        return plots.trajectory_figure(table1_2, "time", LONG_TITLE)

    by_savefig = figure()
    by_savefig.savefig(tmp_path / "savefig.png")
    by_savefig.set_size_inches(6.0, 4.0)  # laid out anew for its new size
    by_savefig.savefig(tmp_path / "savefig_small.png")
    draws = []
    real = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, renderer: draws.append(1) or real(self, renderer))
    fig = figure()
    engine = fig.get_layout_engine()
    plots.save(fig, tmp_path / "save.png")
    assert len(draws) == 1 and fig.get_layout_engine() is engine
    assert (tmp_path / "save.png").read_bytes() == (tmp_path / "savefig.png").read_bytes()
    fig.set_size_inches(6.0, 4.0)
    plots.save(fig, tmp_path / "small.png")
    assert (tmp_path / "small.png").read_bytes() == (tmp_path / "savefig_small.png").read_bytes()
