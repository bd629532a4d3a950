"""Figures (matplotlib, PNG): training curves, trajectories, bars, success curves, GIFs.

Every function writes its file and returns the matplotlib Figure, so that callers and
tests can look at what was drawn.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

if "ipykernel" not in sys.modules:  # keep a notebook's inline backend
    matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patches  # noqa: E402

OUTCOME_COLOURS = {1: "tab:green", 2: "tab:red", 3: "tab:orange"}
OUTCOME_NAMES = {1: "success", 2: "collision", 3: "timeout"}


def _save(fig, path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")


def read_metrics(path: str | Path) -> list[dict]:
    """The chunk records of a run's metrics.jsonl (path to the file or its run dir)."""
    path = Path(path)
    if path.is_dir():
        path = path / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average that ignores NaNs."""
    y = np.asarray(y, float)
    if window <= 1 or y.size == 0:
        return y
    out = np.empty_like(y)
    for i in range(y.size):
        part = y[max(0, i - window + 1) : i + 1]
        part = part[np.isfinite(part)]
        out[i] = part.mean() if part.size else np.nan
    return out


def _band(ys: np.ndarray):
    """Mean, min and max over seeds (axis 0), ignoring NaNs; NaN where no seed has
    a value yet (early chunks before the first finished episode) without numpy's
    empty-slice warnings."""
    finite = np.isfinite(ys)
    n = finite.sum(0)
    mean = np.where(n > 0, np.where(finite, ys, 0.0).sum(0) / np.maximum(n, 1), np.nan)
    lo = np.where(n > 0, np.where(finite, ys, np.inf).min(0), np.nan)
    hi = np.where(n > 0, np.where(finite, ys, -np.inf).max(0), np.nan)
    return mean, lo, hi


def training_curves(
    runs: Mapping[str, Sequence[str | Path]], path, window: int = 5, points: int = 200
):
    """Episode return and success rate against episodes, one line per label (the
    mean over its seeds' runs) with the band between the lowest and highest seed."""
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4))
    for label, seeds in runs.items():
        curves = []
        for run in seeds:
            m = read_metrics(run)
            ep = np.array([r["episodes"] for r in m], float)
            ret = np.array(
                [np.nan if r["episode_return"] is None else r["episode_return"] for r in m]
            )
            suc = np.array([np.nan if r["success_rate"] is None else r["success_rate"] for r in m])
            curves.append((ep, smooth(ret, window), smooth(100 * suc, window)))
        top = min(c[0][-1] for c in curves)
        grid = np.linspace(0, top, points)
        for ax, k in ((ax_r, 1), (ax_s, 2)):
            ys = np.array([np.interp(grid, c[0], c[k]) for c in curves])
            n = len(curves)
            mean, lo, hi = _band(ys)
            (line,) = ax.plot(grid, mean, label=f"{label} ({n} seed{'' if n == 1 else 's'})")
            if len(curves) > 1:
                ax.fill_between(grid, lo, hi, alpha=0.2, color=line.get_color())
    ax_r.set(xlabel="episodes", ylabel="episode return", title="Return")
    ax_s.set(xlabel="episodes", ylabel="success rate (%)", title="Success", ylim=(0, 100))
    for ax in (ax_r, ax_s):
        ax.grid(alpha=0.3)
    ax_s.legend(loc="lower right", fontsize=8)
    _save(fig, path)
    return fig


def draw_scene(ax, obstacles, field_half_size=10.0, alpha=1.0, show_motion=True):
    """Obstacles to scale (one environment's arrays, numpy): cylinders as circles,
    boxes as rotated rectangles, motion as arrows of 5 s of travel."""
    center = np.asarray(obstacles.center)
    kind, size = np.asarray(obstacles.kind), np.asarray(obstacles.size)
    angle, active = np.asarray(obstacles.angle), np.asarray(obstacles.active)
    velocity, length = np.asarray(obstacles.velocity), np.asarray(obstacles.half_length)
    rows = zip(center, kind, size, length, angle, active, velocity, strict=True)
    for c, k, s, hl, a, on, v in rows:
        if not on:
            continue
        if k == 0:
            ax.add_patch(patches.Circle(c, s, color="0.3", alpha=alpha, lw=0))
        else:
            ca, sa = math.cos(a), math.sin(a)
            corner = c - np.array([hl * ca - s * sa, hl * sa + s * ca])
            ax.add_patch(
                patches.Rectangle(
                    corner, 2 * hl, 2 * s, angle=math.degrees(a), color="0.3", alpha=alpha, lw=0
                )
            )
        if show_motion and np.any(v != 0):
            ax.annotate(
                "",
                xy=c + 5 * v,
                xytext=c,
                arrowprops=dict(arrowstyle="->", color="tab:blue", lw=0.8),
            )
    h = field_half_size
    ax.set(xlim=(-h, h), ylim=(-h, h), aspect="equal")


def trajectories(
    obstacles,
    paths,
    outcomes,
    lengths,
    path,
    start=None,
    goals=None,
    title: str = "",
    field_half_size: float = 10.0,
):
    """Flight paths of many episodes over one drawn scene, coloured by outcome.

    paths (episodes, steps + 1, 2); lengths (episodes,) steps flown; the scene drawn
    is ``obstacles`` (one episode's, at its start; moving ones with arrows)."""
    fig, ax = plt.subplots(figsize=(6, 6))
    draw_scene(ax, obstacles, field_half_size)
    for p, o, n in zip(paths, outcomes, lengths, strict=True):
        ax.plot(
            p[: int(n) + 1, 0],
            p[: int(n) + 1, 1],
            color=OUTCOME_COLOURS.get(int(o), "k"),
            lw=0.7,
            alpha=0.6,
        )
    if start is not None:
        ax.plot(*np.asarray(start), marker="o", color="k", ms=6, ls="none")
    if goals is not None:
        g = np.asarray(goals).reshape(-1, 2)
        ax.plot(g[:, 0], g[:, 1], marker="*", color="gold", mec="k", ms=12, ls="none")
    handles = [patches.Patch(color=c, label=OUTCOME_NAMES[k]) for k, c in OUTCOME_COLOURS.items()]
    ax.legend(handles=handles, loc="upper right", fontsize=8)
    ax.set_title(title)
    _save(fig, path)
    return fig


def bars(rows: Sequence[Mapping], path, metrics=("L_dis", "N_step")):
    """Grouped bars of L_dis and N_step per scene and run, with 95% CI whiskers.

    rows: {"run", "scene", "<metric>", "<metric>_lo", "<metric>_hi"} dicts."""
    runs = list(dict.fromkeys(r["run"] for r in rows))
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    fig, axes = plt.subplots(1, len(metrics), figsize=(5.5 * len(metrics), 4), squeeze=False)
    width = 0.8 / max(len(runs), 1)
    for ax, metric in zip(axes[0], metrics, strict=True):
        for i, run in enumerate(runs):
            vals, lo, hi = [], [], []
            for scene in scenes:
                r = next((r for r in rows if r["run"] == run and r["scene"] == scene), None)
                v = np.nan if r is None else r[metric]
                vals.append(v)
                lo.append(0 if r is None else v - r[f"{metric}_lo"])
                hi.append(0 if r is None else r[f"{metric}_hi"] - v)
            x = np.arange(len(scenes)) + (i - (len(runs) - 1) / 2) * width
            ax.bar(
                x, vals, width, yerr=[np.nan_to_num(lo), np.nan_to_num(hi)], label=run, capsize=2
            )
        ax.set_xticks(np.arange(len(scenes)), scenes, rotation=30, ha="right")
        ax.set(ylabel={"L_dis": "L_dis (m)", "N_step": "N_step"}.get(metric, metric))
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend(fontsize=8)
    _save(fig, path)
    return fig


def success_curve(
    series: Mapping[str, Sequence[tuple[float, float, float, float]]],
    path,
    xlabel: str,
    title: str = "",
):
    """Success rate against a scene parameter, one line per run with its CI band.

    series: run -> [(x, Rs, lo, hi), ...] in %."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for run, pts in series.items():
        pts = sorted(pts)
        x, y, lo, hi = (np.array(v, float) for v in zip(*pts, strict=True))
        (line,) = ax.plot(x, y, marker="o", ms=3, label=run)
        ax.fill_between(x, lo, hi, alpha=0.2, color=line.get_color())
    ax.set(xlabel=xlabel, ylabel="Rs (%)", ylim=(0, 100), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)
    return fig


def _outlines(obstacles) -> tuple[np.ndarray, list[np.ndarray]]:
    """The active slots and each one's outline relative to its centre (a 32-gon, or
    the rotated rectangle)."""
    kind, size = np.asarray(obstacles.kind), np.asarray(obstacles.size)
    length = np.asarray(obstacles.half_length)
    angle, active = np.asarray(obstacles.angle), np.asarray(obstacles.active)
    on = np.flatnonzero(active)
    ring = np.linspace(0.0, 2 * np.pi, 32, endpoint=False)
    square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    outline = []
    for i in on:
        if kind[i] == 0:
            outline.append(size[i] * np.stack([np.cos(ring), np.sin(ring)], -1))
        else:
            c, s_ = math.cos(angle[i]), math.sin(angle[i])
            half = square * np.array([length[i], size[i]])
            outline.append(half @ np.array([[c, s_], [-s_, c]]))
    return on, outline


def episode_gif(
    frames: Mapping[str, np.ndarray],
    obstacles0,
    beam_angles,
    path,
    field_half_size: float = 10.0,
    goal=None,
    every: int = 2,
    fps: int = 20,
):
    """An animated GIF of one episode: the UAV, its LiDAR beams and the obstacles.

    frames: "pos" (T, 2), "yaw" (T,), "beams" (T, num_beams), "center" (T, N, 2).
    The figure is drawn once; each frame moves its artists (obstacles, beams, trail)."""
    from matplotlib.animation import PillowWriter
    from matplotlib.collections import LineCollection, PolyCollection

    fig, ax = plt.subplots(figsize=(5, 5))
    idx = np.arange(0, len(frames["pos"]), every)
    on, outline = _outlines(obstacles0)
    shapes = PolyCollection([], facecolors="0.3", edgecolors="none")
    ax.add_collection(shapes)
    beams = LineCollection([], colors="tab:cyan", linewidths=0.5)
    ax.add_collection(beams)
    (trail,) = ax.plot([], [], color="tab:green", lw=1)
    uav = ax.add_patch(patches.Circle((0.0, 0.0), 0.25, fill=False, color="k"))
    if goal is not None:
        ax.plot(*goal, marker="*", color="gold", mec="k", ms=12)
    h = field_half_size
    ax.set(xlim=(-h, h), ylim=(-h, h), aspect="equal")
    title = ax.set_title("")
    beam_angles = np.asarray(beam_angles)

    def draw(k):
        t = idx[k]
        centers = frames["center"][t]
        shapes.set_verts([centers[i] + rel for i, rel in zip(on, outline, strict=True)])
        p, yaw = frames["pos"][t], frames["yaw"][t]
        a = yaw + beam_angles
        ends = p + frames["beams"][t][:, None] * np.stack([np.cos(a), np.sin(a)], -1)
        beams.set_segments(np.stack([np.broadcast_to(p, ends.shape), ends], 1))
        trail.set_data(frames["pos"][: t + 1, 0], frames["pos"][: t + 1, 1])
        uav.set_center(p)
        title.set_text(f"step {t}")

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, path, dpi=fig.dpi):
        for k in range(len(idx)):  # one render per frame (FuncAnimation makes two)
            draw(k)
            writer.grab_frame()
    plt.close(fig)
    return fig
