"""The figures of an evaluation (SPEC 7): Rs, Rc, Rl, the success, collision and loss
(timeout) rates in %, with Wilson 95% intervals; L_dis (m) and N_step, the mean path
length and step count of the successful episodes, with Student-t 95% intervals."""

from __future__ import annotations

import math

import numpy as np

from navjax.env import COLLISION, SUCCESS, TIMEOUT

Z95 = 1.959963984540054


def wilson(successes: int, n: int) -> tuple[float, float]:
    """Wilson score 95% interval of a proportion, in [0, 1]."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def mean_ci(values: np.ndarray) -> tuple[float, tuple[float, float]]:
    """Mean and its Student-t 95% interval (NaNs when empty)."""
    values = np.asarray(values, float)
    n = values.size
    if n == 0:
        return float("nan"), (float("nan"), float("nan"))
    mean = float(values.mean())
    if n == 1:
        return mean, (mean, mean)
    from scipy import stats

    half = float(stats.t.ppf(0.975, n - 1) * values.std(ddof=1) / math.sqrt(n))
    return mean, (mean - half, mean + half)


def metrics(outcome: np.ndarray, length: np.ndarray, path_length: np.ndarray) -> dict:
    """Rs, Rc, Rl (%), L_dis (m), N_step, each {"value", "ci95"}, plus ``episodes``."""
    outcome = np.asarray(outcome)
    n = int(outcome.size)
    out: dict = {"episodes": n}
    for name, code in (("Rs", SUCCESS), ("Rc", COLLISION), ("Rl", TIMEOUT)):
        k = int(np.sum(outcome == code))
        lo, hi = wilson(k, n)
        out[name] = {"value": 100.0 * k / max(n, 1), "ci95": [100.0 * lo, 100.0 * hi]}
    ok = outcome == SUCCESS
    for name, values in (("L_dis", path_length), ("N_step", length)):
        mean, (lo, hi) = mean_ci(np.asarray(values)[ok])
        out[name] = {"value": mean, "ci95": [lo, hi]}
    return out
