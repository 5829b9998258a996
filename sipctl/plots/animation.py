"""The backbone over time as an animation (GIF with Pillow, MP4 with ffmpeg)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sipctl.errors import OutputError
from sipctl.io import ANIMATION_SUFFIXES, animation_width, atomic_write, check_writable
from sipctl.plots.common import END, START, new_figure, wrapped
from sipctl.plots.runs import backbone_axes, backbones, motion_samples

if TYPE_CHECKING:
    from sipctl.simulation.trajectory import Trajectory


FIGURE_IN = 4.5  # the frame's width in inches: its layout; the pixels come from the dpi


def ffmpeg_available() -> bool:
    """Is matplotlib's ffmpeg (``animation.ffmpeg_path``, default ``ffmpeg`` on the PATH) there?"""
    from matplotlib.animation import FFMpegWriter

    return bool(FFMpegWriter.isAvailable())


def check_animation_path(path: str | Path) -> Path:
    """``path`` if an animation can be written there (before anything runs): ``.gif``
    (Pillow) or ``.mp4`` (ffmpeg, which must be installed); :class:`OutputError` otherwise."""
    path = check_writable(path, ANIMATION_SUFFIXES)
    if path.suffix.lower() == ".mp4" and not ffmpeg_available():
        raise OutputError(f"cannot write {path}: MP4 needs ffmpeg, which is not on the PATH; "
                          "install ffmpeg or name the file .gif")
    return path


def animate(traj: Trajectory, path: str | Path, fps: int = 20, max_frames: int = 200,
            max_hold: int = 4, size: int | str | None = None) -> Path:
    """The backbone over time as a GIF (Pillow) or MP4 (matplotlib's ``FFMpegWriter``), by
    ``path``'s suffix, written atomically, ``size`` pixels wide (default 800, for slides; text and
    lines scale with it; :func:`sipctl.io.animation_width`).

    Frames are paced by simulated time warped towards motion (:func:`motion_samples`): a
    fast start transient gets frames in proportion to how far the backbone moves, so it
    plays in slow motion and the slow approach to ``q_d`` faster. Each frame shows its time,
    its playback speed against real time, and where it is on a time line of the run. A sample
    is held for at most ``max_hold`` frames (the slowest motion is ``1 / max_hold`` of a
    sample step per frame; a finer ``dt`` gives a smoother transient). The axes
    are drawn once; each frame redraws only what moves onto that background (Agg blitting).
    """
    path = check_animation_path(path)
    width = animation_width(size)
    idx = motion_samples(traj.t, traj.q, max_frames, distinct=False)  # a sample held = slow motion
    first = np.concatenate([[True], idx[1:] != idx[:-1]])
    run_start = np.maximum.accumulate(np.where(first, np.arange(len(idx)), 0))
    idx = idx[np.arange(len(idx)) - run_start < max_hold]
    t = traj.t[idx]
    xy = backbones(traj.q[idx], traj.params, traj.model_info)
    w = 2  # playback speed, simulated s per shown s, averaged over 2 w frames
    ahead, behind = np.minimum(np.arange(len(t)) + w, len(t) - 1), np.maximum(np.arange(len(t)) - w, 0)
    speed = (t[ahead] - t[behind]) / np.maximum(ahead - behind, 1) * fps
    dpi, length = width / FIGURE_IN, traj.params.l
    y_low = min(0.0, float(np.nanmin(xy[:, 1]))) - 0.05 * length
    aw = 3.65  # axes width [in]; the height follows the equal aspect of the backbone box
    ah = aw * (1.05 * length - y_low) / (2.1 * length)
    top, below = 0.35, 1.05
    height = math.ceil((top + ah + below) * dpi / 2) * 2 / dpi  # even pixels, as H.264 needs
    fig = new_figure(FIGURE_IN, height, layout=None)
    fig.set_dpi(dpi)
    ax = fig.add_axes((0.65 / FIGURE_IN, below / height, aw / FIGURE_IN, ah / height))
    backbone_axes(ax, length, y_low + 0.05 * length)
    ax.plot(xy[0, 0], xy[0, 1], color=START, lw=1.0, alpha=0.6)
    ax.set_title(wrapped(f"SIP backbone, {traj.controller.title}, $k = {traj.params.k:g}$", aw, 10),
                 fontsize=10)
    (line,) = ax.plot([], [], color=END, lw=2.5, animated=True)
    (tip,) = ax.plot([], [], "o", color="k", ms=3, animated=True)
    clock = ax.text(0.03, 0.95, "", transform=ax.transAxes, fontsize=9, va="top", family="monospace",
                    animated=True)
    # the whole run as a time line, filled up to this frame's time
    timeline = fig.add_axes((0.65 / FIGURE_IN, 0.28 / height, aw / FIGURE_IN, 0.1 / height))
    timeline.set_xlim(traj.t[0], traj.t[-1])
    timeline.set_ylim(0, 1)
    timeline.set_yticks([])
    timeline.tick_params(axis="x", labelsize=7, pad=1, length=2)
    (done,) = timeline.plot([], [], color=END, lw=6, solid_capstyle="butt", animated=True)
    canvas = fig.canvas
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)
    frames = []
    for i in range(len(idx)):
        canvas.restore_region(background)
        line.set_data(xy[i, 0], xy[i, 1])
        tip.set_data([xy[i, 0, -1]], [xy[i, 1, -1]])
        clock.set_text(f"t = {t[i]:7.3f} s\n{_speed_text(speed[i])}")
        done.set_data([traj.t[0], t[i]], [0.5, 0.5])
        for artist in (line, tip, clock):
            ax.draw_artist(artist)
        timeline.draw_artist(done)
        frames.append(np.asarray(canvas.buffer_rgba()).copy())

    if path.suffix.lower() == ".mp4":
        def write(tmp: Path) -> None:
            writer = _FramesToFFMpeg(fps=fps)
            with writer.saving(fig, str(tmp), dpi=fig.dpi):
                for frame in frames:
                    writer.write_frame(frame)
    else:
        def write(tmp: Path) -> None:
            from PIL import Image

            images = [Image.fromarray(f[..., :3]).quantize(colors=128, method=Image.Quantize.FASTOCTREE)
                      for f in frames]
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(round(1000 / fps)), loop=0)

    return atomic_write(path, write)


def _frames_writer_class():
    from matplotlib.animation import FFMpegWriter

    class FramesToFFMpeg(FFMpegWriter):
        """matplotlib's ``FFMpegWriter`` fed with frames already rendered (RGBA arrays of the
        figure's size), as its own ``grab_frame`` feeds the pipe after a full redraw."""

        def write_frame(self, rgba: np.ndarray) -> None:
            self._proc.stdin.write(np.ascontiguousarray(rgba).tobytes())

    return FramesToFFMpeg


def _FramesToFFMpeg(fps: int):  # noqa: N802 - a class made on first use (matplotlib.animation is heavy)
    return _frames_writer_class()(fps=fps)


def _speed_text(speed: float) -> str:
    if speed < 0.95:
        return f"slow motion x{speed:.2g}"
    if speed > 1.05:
        return f"fast forward x{speed:.2g}"
    return "real time"
