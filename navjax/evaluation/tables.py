"""The paper's Tables 1-4 with our rows beside theirs, as Markdown.

PAPER holds the published Rs / Rc / Rl (%) of SPEC 8 (100 test flights per cell).
Our cells read ``Rs/Rc/Rl`` with the 95% interval of Rs; seeds of one model are pooled.
``comparisons`` tests the paper's orderings with the seeds as the unit (Welch intervals
of the difference in mean Rs).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from navjax.env.scenarios import DENSITY_SCENES, DYNAMIC_SCENES
from navjax.evaluation.metrics import wilson

# Models that are not the paper's method: marked in every table.
OWN_DESIGN = {"navjax"}

DENSITY = list(DENSITY_SCENES)
DYNAMIC = list(DYNAMIC_SCENES)

PAPER: dict[str, dict[str, tuple[int, int, int]]] = {
    "DDPG": dict(
        zip(DENSITY, [(87, 12, 1), (81, 18, 1), (65, 34, 1), (64, 36, 0), (59, 41, 0)], strict=True)
    )
    | dict(
        zip(
            DYNAMIC,
            [(70, 16, 14), (63, 16, 21), (52, 28, 20), (48, 40, 12), (34, 60, 6)],
            strict=True,
        )
    ),
    "TD3": dict(
        zip(DENSITY, [(73, 27, 0), (59, 41, 0), (49, 51, 0), (32, 68, 0), (25, 75, 0)], strict=True)
    )
    | dict(
        zip(DYNAMIC, [(61, 38, 1), (61, 38, 1), (53, 46, 1), (40, 60, 0), (24, 72, 4)], strict=True)
    ),
    "SAC": dict(
        zip(DENSITY, [(94, 6, 0), (93, 7, 0), (87, 13, 0), (73, 27, 0), (65, 35, 0)], strict=True)
    )
    | dict(
        zip(
            DYNAMIC, [(80, 4, 16), (79, 7, 14), (68, 20, 12), (51, 44, 5), (29, 63, 8)], strict=True
        )
    ),
    "Ours": dict(
        zip(DENSITY, [(97, 3, 0), (96, 4, 0), (93, 7, 0), (86, 14, 0), (79, 21, 0)], strict=True)
    )
    | dict(
        zip(DYNAMIC, [(100, 0, 0), (94, 6, 0), (81, 19, 0), (63, 37, 0), (42, 58, 0)], strict=True)
    ),
    "Model 1": {
        "density-3": (88, 12, 0),
        "density-4": (81, 19, 0),
        "density-5": (77, 23, 0),
        "dynamic-3": (79, 21, 0),
        "dynamic-4": (52, 48, 0),
        "dynamic-5": (37, 63, 0),
    },
    "Model 2": {
        "density-3": (88, 12, 0),
        "density-4": (77, 23, 0),
        "density-5": (75, 25, 0),
        "dynamic-3": (62, 37, 1),
        "dynamic-4": (36, 64, 0),
        "dynamic-5": (26, 74, 0),
    },
}

# Our model names against the paper's row names.
PAPER_NAME = {
    "ddpg": "DDPG",
    "td3": "TD3",
    "sac": "SAC",
    "ours": "Ours",
    "model1": "Model 1",
    "model2": "Model 2",
}

TABLES = (
    (
        "Table 1: density scenes 1-5 (N_obs 90, 120, 150, 180, 210)",
        DENSITY,
        ["ddpg", "td3", "sac", "ours", "navjax"],
    ),
    (
        "Table 2: dynamic scenes 1-5 (obstacle speed 0.01, 0.05, 0.10, 0.15, 0.20 m/s)",
        DYNAMIC,
        ["ddpg", "td3", "sac", "ours", "navjax"],
    ),
    (
        "Table 3: reward models, density scenes 3-5",
        DENSITY[2:],
        ["model1", "model2", "ours", "navjax"],
    ),
    (
        "Table 4: reward models, dynamic scenes 3-5",
        DYNAMIC[2:],
        ["model1", "model2", "ours", "navjax"],
    ),
)

# The paper's claims as (better, worse) pairs, tested by ``comparisons``.
CLAIMS = (
    ("ours", "sac"),
    ("sac", "td3"),
    ("sac", "ddpg"),
    ("ours", "model1"),
    ("ours", "model2"),
    ("navjax", "ours"),
)


def short_name(scene: str) -> str:
    """A scene's column name: "density-3" -> "den 3", "dynamic-5" -> "dyn 5"."""
    return scene.replace("density-", "den ").replace("dynamic-", "dyn ")


def label(model: str) -> str:
    """The row name of one of our models."""
    if model in OWN_DESIGN:
        return f"**{model} model** (own design, not the paper's)"
    return f"**navjax {model}**"


def pool(rows: Iterable[Mapping]) -> dict[tuple[str, str], dict]:
    """(model, scene) -> pooled counts over seeds: episodes, successes, collisions, timeouts."""
    out: dict[tuple[str, str], dict] = {}
    for r in rows:
        cell = out.setdefault(
            (r["model"], r["scene"]),
            dict(episodes=0, successes=0, collisions=0, timeouts=0, seeds=0),
        )
        for k in ("episodes", "successes", "collisions", "timeouts"):
            cell[k] += int(r[k])
        cell["seeds"] += 1
    return out


def cell(c: Mapping) -> str:
    n = c["episodes"]
    rs, rc, rl = (100 * c[k] / n for k in ("successes", "collisions", "timeouts"))
    lo, hi = wilson(c["successes"], n)
    return f"{rs:.1f}/{rc:.1f}/{rl:.1f} [{100 * lo:.1f}-{100 * hi:.1f}]"


def markdown(rows: Iterable[Mapping]) -> str:
    """Tables 1-4 with the paper's rows and ours (Rs/Rc/Rl in %, [95% CI of Rs])."""
    pooled = pool(rows)
    parts = [
        "Rs/Rc/Rl in %. Paper rows: 100 test flights per cell, no intervals. navjax rows: "
        "episodes pooled over seeds, [95% Wilson interval of Rs]. The `navjax model` row is "
        "our own design (trained on a mix of dense static and sparse moving scenes, "
        "`configs/navjax.yaml`), not the paper's method.",
    ]
    for title, scenes, order in TABLES:
        head = (
            "| | "
            + " | ".join(
                s.replace("density-", "scene ").replace("dynamic-", "scene ") for s in scenes
            )
            + " |"
        )
        lines = [f"### {title}", "", head, "|" + " --- |" * (len(scenes) + 1)]
        for model in order:
            paper = PAPER.get(PAPER_NAME.get(model, ""), {})
            if paper:
                lines.append(
                    f"| paper {PAPER_NAME[model]} | "
                    + " | ".join("/".join(map(str, paper[s])) for s in scenes)
                    + " |"
                )
            seeds = max(
                (pooled[(model, s)]["seeds"] for s in scenes if (model, s) in pooled), default=0
            )
            if seeds:
                cells = [cell(pooled[(model, s)]) if (model, s) in pooled else "-" for s in scenes]
                plural = "s" if seeds > 1 else ""
                lines.append(
                    f"| {label(model)} ({seeds} seed{plural}) | " + " | ".join(cells) + " |"
                )
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def at_a_glance(
    rows: Iterable[Mapping], order=("ddpg", "td3", "sac", "model1", "model2", "ours", "navjax")
) -> str:
    """Markdown: Rs (%) of every model on the ten paper scenes, seeds pooled, each of our
    rows under the paper's row of the same model (where the paper has one)."""
    pooled = pool(rows)
    scenes = DENSITY + DYNAMIC
    short = [short_name(s) for s in scenes]
    lines = [
        "### Rs at a glance (%, seeds pooled; paper: 100 flights per cell)",
        "",
        "| | " + " | ".join(short) + " |",
        "|" + " --- |" * (len(scenes) + 1),
    ]
    for model in order:
        paper = PAPER.get(PAPER_NAME.get(model, ""), {})
        if paper:
            lines.append(
                f"| paper {PAPER_NAME[model]} | "
                + " | ".join(str(paper[s][0]) if s in paper else "-" for s in scenes)
                + " |"
            )
        cells = [
            f"{100 * pooled[(model, s)]['successes'] / pooled[(model, s)]['episodes']:.1f}"
            if (model, s) in pooled
            else "-"
            for s in scenes
        ]
        if any(c != "-" for c in cells):
            lines.append(f"| {label(model)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def seed_rates(rows: Iterable[Mapping]) -> dict[tuple[str, str], list[float]]:
    """(model, scene) -> Rs (%) of each seed (each run) in ``rows``."""
    out: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        out.setdefault((r["model"], r["scene"]), []).append(
            100 * int(r["successes"]) / int(r["episodes"])
        )
    return out


def welch(a: list[float], b: list[float]) -> tuple[float, float, float]:
    """mean(a) - mean(b) with its 95% Welch t interval (seeds as samples); the interval
    is (nan, nan) with fewer than two seeds on a side, and the difference itself when
    neither side varies."""
    from scipy import stats

    a, b = np.asarray(a, float), np.asarray(b, float)
    diff = float(a.mean() - b.mean())
    if len(a) < 2 or len(b) < 2:
        return diff, float("nan"), float("nan")
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = float(np.sqrt(va + vb))
    if se == 0:
        return diff, diff, diff
    df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = float(stats.t.ppf(0.975, df)) * se
    return diff, diff - half, diff + half


def comparisons(
    rows: Iterable[Mapping],
    claims=CLAIMS,
    scenes=DENSITY + DYNAMIC,
    title: str = "The paper's orderings, seeds as the unit",
) -> str:
    """Markdown: for each claim "a > b" and scene, the difference in mean Rs over seeds
    (points) with its 95% Welch interval, and a verdict: ``>`` (interval above 0),
    ``<`` (below 0), ``~`` (contains 0)."""
    rates = seed_rates(rows)
    short = [short_name(s) for s in scenes]
    lines = [
        f"### {title}",
        "",
        "Difference in mean Rs over seeds (points) [95% Welch interval]; `>`: the claim "
        "holds (interval above 0), `<`: the opposite holds, `~`: not resolved.",
        "",
        "| claim | " + " | ".join(short) + " | holds on |",
        "|" + " --- |" * (len(scenes) + 2),
    ]
    header = len(lines)
    for a, b in claims:
        cells, held, tested = [], 0, 0
        for scene in scenes:
            if (a, scene) not in rates or (b, scene) not in rates:
                cells.append("-")
                continue
            d, lo, hi = welch(rates[(a, scene)], rates[(b, scene)])
            tested += 1
            verdict = ">" if lo > 0 else "<" if hi < 0 else "~"
            held += verdict == ">"
            ci = "" if np.isnan(lo) else f" [{lo:+.1f}, {hi:+.1f}]"
            cells.append(f"{verdict} {d:+.1f}{ci}")
        if tested:
            lines.append(f"| {a} > {b} | " + " | ".join(cells) + f" | {held} of {tested} |")
    if len(lines) == header:
        return ""
    return "\n".join(lines) + "\n"


def first_reaching(records: list[dict], threshold: float) -> dict | None:
    """The first chunk record whose success rate over the last episodes reaches
    ``threshold`` (a fraction), or None."""
    for r in records:
        rate = r.get("recent_success_rate")
        if rate is not None and rate >= threshold:
            return r
    return None


def learning_speed(
    metrics_by_model: Mapping[str, list[list[dict]]], thresholds=(0.5, 0.8, 0.9)
) -> str:
    """Markdown: training episodes (and seconds) until the success rate over the last
    >= 200 episodes first reaches each threshold, per model (mean and range over seeds),
    and the final training success rate."""
    head = (
        "| model | seeds | "
        + " | ".join(f"episodes to {int(100 * t)}%" for t in thresholds)
        + " | seconds to 90% | final training success |"
    )
    lines = [
        "### Learning speed (training episodes, mean [min-max] over seeds)",
        "",
        head,
        "|" + " --- |" * (len(thresholds) + 4),
    ]

    def fmt(values):
        if not values:
            return "never"
        if len(values) == 1:
            return f"{values[0]:.0f}"
        return f"{np.mean(values):.0f} [{min(values):.0f}-{max(values):.0f}]"

    for model, seeds in metrics_by_model.items():
        cells = []
        for t in thresholds:
            hits = [first_reaching(rec, t) for rec in seeds]
            vals = [h["episodes"] for h in hits if h is not None]
            missed = len(seeds) - len(vals)
            cells.append(fmt(vals) + (f" ({missed} never)" if vals and missed else ""))
        secs = [h["time_s"] for h in (first_reaching(rec, 0.9) for rec in seeds) if h]
        final = [
            100 * rec[-1]["recent_success_rate"]
            for rec in seeds
            if rec and rec[-1].get("recent_success_rate") is not None
        ]
        lines.append(
            f"| {model} | {len(seeds)} | " + " | ".join(cells) + f" | {fmt(secs)} | {fmt(final)}% |"
        )
    return "\n".join(lines) + "\n"
