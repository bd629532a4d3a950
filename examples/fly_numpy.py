"""Fly an exported navjax policy with NumPy and onnxruntime only (no JAX, no navjax).

    python -m navjax.export --run results/default-run --onnx policy.onnx
    python examples/fly_numpy.py policy.onnx          # 10 flights, one field each

The loop is what a robot's control node runs every control period (0.1 s): read the
LiDAR scan, the pose and the goal; build the observation (`ObservationBuilder`, the
layout in examples/README.md); run the policy; turn its action into a (v, yaw rate)
command. Here a small simulated world (cylinders, a ray-cast scan, unicycle motion)
stands in for the sensors and the airframe; on a real UAV the scan comes from the
LiDAR driver, the pose from odometry, and the command goes to the flight controller.
"""

from __future__ import annotations

import math
import sys

import numpy as np


def load_policy(path: str):
    """An onnxruntime session of the policy and its metadata (the ``navjax.*`` keys)."""
    import onnxruntime as ort

    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    raw = sess.get_modelmeta().custom_metadata_map
    meta = {k.removeprefix("navjax."): v for k, v in raw.items() if k.startswith("navjax.")}
    for k in ("fov", "range_min", "range_max", "max_speed", "max_yaw_rate", "dt"):
        meta[k] = float(meta[k])
    for k in ("field_half_size", "goal_radius", "collision_clearance", "memory_decay"):
        meta[k] = float(meta.get(k, "nan"))
    meta["num_beams"] = int(float(meta["num_beams"]))
    meta["memory_cells"] = int(float(meta.get("memory_cells", "40")))
    return sess, meta


def wrap(angle):
    """An angle in [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def beam_angles(meta) -> np.ndarray:
    """Beam i's angle from the heading, rad: -fov/2 ... +fov/2, evenly spaced."""
    return np.linspace(-meta["fov"] / 2, meta["fov"] / 2, meta["num_beams"])


class ObservationBuilder:
    """The navjax observation from raw sensor values, one control period at a time.

    Call `reset` at the start of a flight, then once per period with the scan (m, one
    distance per beam, clipped to [range_min, range_max]), the pose (x, y in m, yaw in
    rad), the goal (x, y in m) and the (v, yaw rate) command executed over the last
    period (0, 0 before the first). The changes (scan, yaw, accelerations) are over one
    period, and 0 at the first call after `reset`; the accelerations are 0 at the second
    call too, since the first command has none before it to change from.
    """

    BUILDS = ("baseline", "proposed", "memory")

    def __init__(self, meta):
        if meta["state_space"] not in self.BUILDS:
            raise ValueError(
                f"state_space={meta['state_space']!r}: this example builds the "
                f"{', '.join(self.BUILDS)} states; the plan's map (plan, carrot) is navjax's"
            )
        self.meta = meta
        self.theta = beam_angles(meta)
        # "memory": the read points around the UAV, 12 directions x (1.5, 3, 5) m.
        phi = np.arange(12) * (2 * math.pi / 12)
        r = np.array([1.5, 3.0, 5.0])
        self.offsets = r[None, :, None] * np.stack([np.cos(phi), np.sin(phi)], -1)[:, None]
        self.offsets = self.offsets.reshape(-1, 2).astype(np.float32)
        self.reset()

    def reset(self):
        self.prev = None  # (scan, yaw, v, yaw rate) of the last call
        self.calls = 0
        n = self.meta["memory_cells"]
        self.grid = np.zeros((n, n, 2), np.float32)  # hits, visits

    def _cells(self, points):
        n, h = self.meta["memory_cells"], np.float32(self.meta["field_half_size"])
        idx = np.floor((points + h) * np.float32(n / (2 * h))).astype(int)
        return np.clip(idx, 0, n - 1), np.all((idx >= 0) & (idx < n), axis=-1)

    def memory(self, scan, x, y, yaw) -> np.ndarray:
        """The memory's 72 entries: fade, mark this scan's hits and the UAV's cell,
        then read hits and visits at the points around it (outside the field: a hit)."""
        m, pos = self.meta, np.array([x, y], np.float32)
        if self.calls > 1:
            self.grid *= np.float32(m["memory_decay"])
        ang = np.float32(yaw) + self.theta.astype(np.float32)
        ends = pos + scan[:, None].astype(np.float32) * np.stack([np.cos(ang), np.sin(ang)], -1)
        idx, inside = self._cells(ends)
        hit = inside & (scan < m["range_max"] - 1e-3)
        self.grid[idx[hit, 0], idx[hit, 1], 0] = 1.0
        (cx, cy), _ = self._cells(pos)
        self.grid[cx, cy, 1] = min(self.grid[cx, cy, 1] + np.float32(0.05), 1.0)
        c, s = np.cos(np.float32(yaw)), np.sin(np.float32(yaw))
        o = self.offsets
        world = pos + np.stack([c * o[:, 0] - s * o[:, 1], s * o[:, 0] + c * o[:, 1]], -1)
        idx, inside = self._cells(world)
        cells = self.grid[idx[:, 0], idx[:, 1]]
        hits, visits = np.where(inside, cells[:, 0], 1.0), np.where(inside, cells[:, 1], 0.0)
        return np.concatenate([hits, visits])

    def __call__(self, scan, x, y, yaw, goal, v, w) -> np.ndarray:
        m = self.meta
        scan = np.clip(np.asarray(scan, np.float64), m["range_min"], m["range_max"])
        if self.prev is None:
            d_scan, d_yaw, a_lin, a_yaw = np.zeros_like(scan), 0.0, 0.0, 0.0
        else:
            p_scan, p_yaw, p_v, p_w = self.prev
            d_scan, d_yaw = scan - p_scan, wrap(yaw - p_yaw)
            first_command = self.calls == 1
            a_lin = 0.0 if first_command else (v - p_v) / m["dt"]
            a_yaw = 0.0 if first_command else (w - p_w) / m["dt"]
        self.prev = (scan, yaw, v, w)
        self.calls += 1
        gx, gy = goal[0] - x, goal[1] - y
        d_goal = math.hypot(gx, gy)
        beta = wrap(math.atan2(gy, gx) - yaw)
        r, pi = m["range_max"], math.pi
        tail = [
            v / m["max_speed"],
            w / m["max_yaw_rate"],
            a_lin / (m["max_speed"] / m["dt"]),
            a_yaw / (2 * m["max_yaw_rate"] / m["dt"]),
            d_goal / (2 * math.sqrt(2) * m["field_half_size"]),
            beta / pi,
        ]
        if m["state_space"] == "baseline":
            obs = [*(scan / r), *tail]
        else:  # "proposed": (d_i, theta_i) pairs, yaw, scan changes, yaw change, tail
            pairs = np.stack([scan / r, self.theta / pi], -1).reshape(-1)
            obs = [*pairs, yaw / pi, *(d_scan / r), d_yaw / pi, *tail]
            if m["state_space"] == "memory":  # then the map-like memory
                obs += [*self.memory(scan, x, y, yaw)]
        return np.asarray(obs, np.float32)


def command(action, meta) -> tuple[float, float]:
    """(v m/s, yaw rate rad/s) of an action in [-1, 1]^2."""
    a = np.clip(np.nan_to_num(np.asarray(action, np.float64), nan=0.0), -1.0, 1.0)
    return meta["max_speed"] * (a[0] + 1.0) / 2.0, meta["max_yaw_rate"] * a[1]


def scan_cylinders(x, y, yaw, centres, radii, meta) -> np.ndarray:
    """A simulated scan: each beam's distance to the first cylinder it meets."""
    ang = yaw + beam_angles(meta)
    ux, uy = np.cos(ang)[:, None], np.sin(ang)[:, None]
    fx, fy = centres[None, :, 0] - x, centres[None, :, 1] - y
    b = fx * ux + fy * uy  # the centre's projection on the beam
    e2 = fx * fx + fy * fy - b * b
    half = np.sqrt(np.maximum(radii[None] ** 2 - e2, 0.0))
    hit = np.where((e2 <= radii[None] ** 2) & (b + half >= 0), np.maximum(b - half, 0.0), np.inf)
    return np.clip(hit.min(axis=1), meta["range_min"], meta["range_max"])


def fly(path: str, seed: int = 0, max_steps: int = 500, verbose: bool = True) -> dict:
    """One flight from (0, -7) to (0, 7) through a random field of 40 cylinders."""
    sess, meta = load_policy(path)
    rng = np.random.default_rng(seed)
    centres = rng.uniform([-6, -4.5], [6, 4.5], (40, 2))
    radii = np.full(40, 0.15)
    x, y, yaw, goal = 0.0, -7.0, math.pi / 2, (0.0, 7.0)
    build = ObservationBuilder(meta)
    v = w = 0.0
    outcome, path_m, steps = "timeout", 0.0, 0
    while steps < max_steps:
        steps += 1
        scan = scan_cylinders(x, y, yaw, centres, radii, meta)
        obs = build(scan, x, y, yaw, goal, v, w)
        action = sess.run(["action"], {"observation": obs[None]})[0][0]
        v, w = command(action, meta)
        yaw = wrap(yaw + w * meta["dt"])  # turn, then move along the new heading
        x, y = x + v * meta["dt"] * math.cos(yaw), y + v * meta["dt"] * math.sin(yaw)
        path_m += v * meta["dt"]
        gap = np.min(np.hypot(centres[:, 0] - x, centres[:, 1] - y) - radii)
        if gap < meta["collision_clearance"]:
            outcome = "collision"
            break
        if math.hypot(goal[0] - x, goal[1] - y) <= meta["goal_radius"]:
            outcome = "success"
            break
    if verbose:
        print(f"{outcome} after {steps} steps ({path_m:.1f} m), at ({x:.2f}, {y:.2f})")
    return {"outcome": outcome, "steps": steps, "path_m": path_m}


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit("usage: python examples/fly_numpy.py POLICY.onnx [FLIGHTS]")
    flights = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    try:
        outcomes = [fly(sys.argv[1], seed)["outcome"] for seed in range(flights)]
    except ValueError as err:
        sys.exit(f"error: {err}")
    print(f"{outcomes.count('success')} of {flights} flights reached the goal")
