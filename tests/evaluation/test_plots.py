"""The figures write non-empty PNGs with what they should show."""

import json
import warnings

import jax
import numpy as np
import pytest

import navjax


@pytest.fixture(scope="module")
def plots():
    """navjax.evaluation.plots, imported when a test here runs rather than while every
    pytest process collects (matplotlib takes 0.4 s to import)."""
    from navjax.evaluation import plots

    return plots


def fake_run(path, seed):
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True)
    lines = []
    for k in range(1, 21):
        lines.append(
            json.dumps(
                {
                    "chunk": k,
                    "episodes": 50 * k + seed,
                    "episode_return": float(rng.normal(10 * k, 5)),
                    "success_rate": min(1.0, 0.05 * k),
                }
            )
        )
    (path / "metrics.jsonl").write_text("\n".join(lines))
    return path


def nonempty_png(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 2000


def test_training_curves(plots, tmp_path):
    runs = {
        "ours": [fake_run(tmp_path / f"o{s}", s) for s in range(3)],
        "sac": [fake_run(tmp_path / "s0", 7)],
    }
    fig = plots.training_curves(runs, tmp_path / "curves.png")
    nonempty_png(tmp_path / "curves.png")
    ax_return, ax_success = fig.axes
    assert len(ax_return.lines) == 2 and len(ax_success.lines) == 2
    assert len(ax_return.collections) == 1  # a band only where there are several seeds


def test_training_curves_before_any_episode_ends(plots, tmp_path):
    """Early chunks of a short run have no finished episode yet (None in the
    metrics): the curve is blank there, with no numpy warning."""
    runs = []
    for seed in range(2):
        run = fake_run(tmp_path / f"early{seed}", seed)
        records = [json.loads(x) for x in run.joinpath("metrics.jsonl").read_text().splitlines()]
        for r in records[:8]:
            r["episode_return"] = r["success_rate"] = None
        run.joinpath("metrics.jsonl").write_text("\n".join(json.dumps(r) for r in records))
        runs.append(run)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig = plots.training_curves({"ours": runs}, tmp_path / "c.png", window=1)
    y = fig.axes[1].lines[0].get_ydata()
    assert np.isfinite(y).any() and np.isnan(y[:5]).all()


def test_trajectories(plots, tmp_path):
    env, params = navjax.make_env("dynamic-3")
    _, state = jax.jit(env.reset)(jax.random.key(0), params)
    paths = np.cumsum(np.random.default_rng(0).normal(0, 0.05, (10, 51, 2)), axis=1)
    outcomes = np.array([1] * 5 + [2] * 4 + [3])
    fig = plots.trajectories(
        jax.device_get(state.obstacles),
        paths,
        outcomes,
        np.full(10, 50),
        tmp_path / "traj.png",
        start=params.start,
        goals=params.goals,
    )
    nonempty_png(tmp_path / "traj.png")
    ax = fig.axes[0]
    assert len(ax.lines) == 10 + 2  # flights, start, goal
    assert len(ax.patches) >= 30  # every obstacle drawn
    assert sum(1 for t in ax.texts) >= 30  # and its motion arrow


def test_episode_gif_moves_the_obstacles(plots, tmp_path):
    from PIL import Image

    from navjax.env.lidar import beam_angles

    env, params = navjax.make_env("dynamic-3")
    _, state = jax.jit(env.reset)(jax.random.key(0), params)
    obstacles = jax.device_get(state.obstacles)
    t = np.arange(21.0)[:, None]
    frames = {
        "pos": np.array([-5.0, -5.0]) + 0.1 * t * np.ones(2),
        "yaw": np.zeros(21),
        "beams": np.full((21, 25), 2.0),
        "center": np.asarray(obstacles.center) + t[:, :, None] * np.asarray(obstacles.velocity),
    }
    path = tmp_path / "e.gif"
    plots.episode_gif(frames, obstacles, np.asarray(beam_angles(params)), path, goal=(5.0, 5.0))
    gif = Image.open(path)
    assert gif.n_frames == 11  # every second step
    first = np.asarray(gif.convert("RGB"))
    gif.seek(10)
    last = np.asarray(gif.convert("RGB"))
    assert first.shape == last.shape and (first != last).any(axis=-1).mean() > 0.005


def test_bars_and_success_curve(plots, tmp_path):
    rows = [
        dict(
            run=r,
            scene=s,
            L_dis=7.0 + i,
            L_dis_lo=6.5 + i,
            L_dis_hi=7.5 + i,
            N_step=150.0,
            N_step_lo=140.0,
            N_step_hi=160.0,
        )
        for i, r in enumerate(("ours", "sac"))
        for s in ("density-1", "density-2")
    ]
    fig = plots.bars(rows, tmp_path / "bars.png")
    nonempty_png(tmp_path / "bars.png")
    assert len(fig.axes[0].patches) == 4 and len(fig.axes[1].patches) == 4
    series = {
        m: [(x, 90 - x / 10, 85 - x / 10, 95 - x / 10) for x in (30, 90, 150)]
        for m in ("ours", "sac", "td3")
    }
    fig = plots.success_curve(series, tmp_path / "rs.png", "N_obs")
    nonempty_png(tmp_path / "rs.png")
    assert len(fig.axes[0].lines) == 3
