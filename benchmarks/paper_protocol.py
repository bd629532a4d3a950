"""The paper's claims under the paper's own budget: the six models in its data regime.

Each model of ``configs/paper-protocol/`` trains its seeds together in one vmapped
program: one environment, a 10,000-transition buffer, one update per environment
step, E_max = 400. Each seed's actor is exported as it passes each of ``--episodes``
(100, 200, 400 by default: checkpoints of one run, not separate runs), then every
export flies the first ``--suite-episodes`` episodes of each of the ten paper suites.
The orderings the paper claims are tested with the seed as the unit (an exact one-sided
sign-flip test of the mean paired difference, over seeds per scene and over the ten
scenes), and a figure shows Rs against the training budget.

    python benchmarks/paper_protocol.py                      # six models x 5 seeds, 400 episodes
    python benchmarks/paper_protocol.py --models ours sac --episodes 100 200 400 1000 3000
    python benchmarks/paper_protocol.py --models paper-width paper-width-sac --seeds 3
    python benchmarks/paper_protocol.py --report              # tables and figure from what is there

A model's training is checkpointed every ``--save-every`` seconds under
``<out>/<model>/checkpoints/``; the same command started again goes on from there (and
passes over the models it finished), so ``--stop-after S`` splits a run of many hours
into calls of S seconds.

Policies: ``results/paper-protocol/<model>/seed<k>/e<N>/`` (`navjax.load_policy`), with
``summary.json`` (the episodes, steps and seconds at the export); per model, ``train.json``
holds its per-chunk episode returns, its wall-clock and the machine.
``results/paper-protocol/results.json`` and ``results.md`` hold the evaluation and tests.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import os
import shutil
import sys
import time
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax import config as config_lib  # noqa: E402
from navjax.evaluation import suites  # noqa: E402
from navjax.policy import save_policy  # noqa: E402
from navjax.training import checkpoint, compiled  # noqa: E402
from navjax.xla import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs" / "paper-protocol"
MODELS = ("ours", "sac", "td3", "ddpg", "model1", "model2")
WIDE = ("paper-width", "paper-width-sac")
SCENES = tuple(f"density-{i}" for i in range(1, 6)) + tuple(f"dynamic-{i}" for i in range(1, 6))
# The paper's claims, as (better, worse): proposed > SAC > DDPG > TD3, and the dynamic
# reward beats both fixed-schedule variants of the proposed state.
CLAIMS = (("ours", "sac"), ("sac", "ddpg"), ("ddpg", "td3"), ("ours", "model1"), ("ours", "model2"))
WIDE_CLAIMS = (("paper-width", "paper-width-sac"),)
# The paper's reading of its training curves: episodes to convergence.
PAPER_CONVERGENCE = {"ours": 150, "sac": 200, "ddpg": 200, "td3": 300}


def export_dir(out: Path, model: str, seed: int, episodes: int) -> Path:
    return out / model / f"seed{seed}" / f"e{episodes}"


def train_model(
    model: str,
    seeds: list[int],
    budgets: list[int],
    out: Path,
    overrides=(),
    save_every_s: float = 600.0,
    deadline: float | None = None,
) -> dict | None:
    """Train ``seeds`` of ``model`` together until every seed passed the last budget;
    export each seed's actor at the end of the chunk where it passed each budget.
    ``overrides``: key=value over the model's config.

    A long run is checkpointed (``out/<model>/checkpoints/``) every ``save_every_s``
    seconds of training and goes on from its newest checkpoint when called again, bit
    for bit on the same kind of machine; each stretch's seconds and machine are kept.
    Past ``deadline`` (a ``time.time()``), at the end of a chunk, it checkpoints and
    returns None: call it again to go on."""
    cfg = config_lib.load(
        CONFIGS / f"{model}.yaml", [f"train.max_episodes={max(budgets)}", *overrides]
    )
    trainer, init, _, _ = programs = compiled.programs(cfg)
    here = out / model
    seeds_array = jnp.asarray(seeds)
    identity = {"config": config_lib.to_yaml(cfg), "seeds": list(seeds),
                "budgets": sorted(budgets)}  # fmt: skip
    t0 = time.perf_counter()
    left = {i: sorted(budgets) for i in range(len(seeds))}
    curve = [[] for _ in seeds]  # per chunk: (episodes so far, episodes in it, return sum)
    prior, stretches, chunks = 0.0, [], 0
    done_before = here / "train.json"
    if not checkpoint.steps(here) and done_before.is_file():
        record = json.loads(done_before.read_text())
        if [record["config"], record["seeds"], sorted(record["budgets"])] == list(
            identity.values()
        ):
            print(f"{model}: trained already ({done_before})", flush=True)
            return record
    if checkpoint.steps(here):
        restored = checkpoint.restore(
            here, jax.eval_shape(init, seeds_array), identity, on_skip=print
        )
        # Placed as a fresh state is: else the chunk compiles a second time.
        rs = jax.device_put(restored.state, compiled.home(trainer))
        meta = restored.meta
        left = {int(i): v for i, v in meta["left"].items()}
        curve, prior, stretches = meta["curve"], meta["elapsed_s"], meta["stretches"]
        chunks = restored.step
        print(f"{model}: going on after chunk {chunks} ({prior:.0f} s of training so far)",
              flush=True)  # fmt: skip
    else:
        rs = init(seeds_array)

    def elapsed() -> float:
        return prior + time.perf_counter() - t0

    def stretch() -> dict:
        return {"from_chunk": start, "to_chunk": chunks, "seconds": time.perf_counter() - t0,
                "machine": machine()}  # fmt: skip

    def save() -> None:
        meta = {"identity": identity, "left": left, "curve": curve, "elapsed_s": elapsed(),
                "stretches": [*stretches, stretch()]}  # fmt: skip
        checkpoint.save(here, chunks, rs, meta, keep=1)

    start, saved = chunks, time.perf_counter()
    steps_cap = cfg.train.total_env_steps
    while any(left.values()):
        rs, raw = programs.next_chunk(rs)
        chunks += 1
        keep = ("episode", "episodes", "return_sum", "env_steps")
        raw = jax.device_get({k: raw[k] for k in keep})
        for i, seed in enumerate(seeds):
            done = float(raw["episode"][i])
            curve[i].append([done, int(raw["episodes"][i]), float(raw["return_sum"][i])])
            while left[i] and done >= left[i][0]:
                n = left[i].pop(0)
                actor = trainer.agent.actor_params(compiled.seed_state(rs, i).agent)
                where = export_dir(out, model, seed, n)
                named = dataclasses.replace(cfg, seed=seed, name=f"{cfg.name}-seed{seed}-e{n}")
                save_policy(where, named, actor)
                summary = {
                    "model": model,
                    "seed": seed,
                    "budget_episodes": n,
                    "episodes": done,
                    "env_steps": int(raw["env_steps"][i]),
                    "time_s": elapsed(),
                }
                (where / "summary.json").write_text(json.dumps(summary, indent=2))
                steps, secs = summary["env_steps"], summary["time_s"]
                print(f"{model} seed {seed}: exported at {done:.0f} episodes "
                      f"({steps:,} steps, {secs:.0f} s)", flush=True)  # fmt: skip
        if int(np.min(raw["env_steps"])) >= steps_cap:
            print(f"{model}: {steps_cap:,} env steps before every budget; stopped", flush=True)
            break
        if any(left.values()) and deadline is not None and time.time() >= deadline:
            save()
            print(f"{model}: stopped at the deadline after chunk {chunks} "
                  f"({elapsed():.0f} s of training); run again to go on", flush=True)  # fmt: skip
            return None
        if time.perf_counter() - saved >= save_every_s:
            save()
            saved = time.perf_counter()
    record = {
        "model": model,
        "seeds": seeds,
        "budgets": budgets,
        "train_seconds": elapsed(),
        "curve": curve,
        "config": config_lib.to_yaml(cfg),
        "machine": machine(),
    }
    if stretches:  # trained in more than one call: each call's seconds and machine
        record["stretches"] = [*stretches, stretch()]
    here.mkdir(parents=True, exist_ok=True)
    tmp = here / f"train.json.tmp-{os.getpid()}"
    tmp.write_text(json.dumps(record))
    tmp.replace(here / "train.json")
    shutil.rmtree(checkpoint.checkpoint_dir(here), ignore_errors=True)
    return record


def evaluate_exports(out: Path, models, episodes: int, cache: dict) -> dict:
    """Rs (%) of every export on the first ``episodes`` of each paper suite:
    ``{model: {seed: {budget: {scene: Rs}}}}``; ``cache`` holds earlier answers."""
    loaded = {s: suites.load(ROOT / "suites" / f"{s}.npz").first(episodes) for s in SCENES}
    for model in models:
        for where in sorted((out / model).glob("seed*/e*")):
            seed, budget = where.parent.name.removeprefix("seed"), where.name.removeprefix("e")
            slot = cache.setdefault(model, {}).setdefault(seed, {})
            if budget in slot and len(slot[budget]) == len(SCENES):
                continue
            policy = navjax.load_policy(where)
            slot[budget] = {
                s: 100.0 * float(np.mean(suites.run(policy, suite)["outcome"] == 1))
                for s, suite in loaded.items()
            }
            print(f"{model} seed {seed} e{budget}: mean Rs "
                  f"{np.mean(list(slot[budget].values())):.1f}", flush=True)  # fmt: skip
    return cache


def sign_flip_p(diffs: np.ndarray) -> float:
    """Exact one-sided p of a mean paired difference > 0: the share of the 2^n sign
    patterns whose mean is at least the observed one (n = len(diffs) <= 16)."""
    diffs = np.asarray(diffs, float)
    observed = diffs.mean()
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=len(diffs))))
    return float(np.mean((signs * diffs).mean(axis=1) >= observed - 1e-12))


def _rs(results: dict, model: str, budget: str) -> np.ndarray | None:
    """(seeds, scenes) Rs of a model's exports at ``budget``; None where missing."""
    seeds = results.get(model, {})
    rows = [seeds[s][budget] for s in sorted(seeds, key=int) if budget in seeds[s]]
    if not rows:
        return None
    return np.array([[row[s] for s in SCENES] for row in rows])


def tests(results: dict, budget: str, claims) -> list[dict]:
    """Each claim at ``budget``: per scene, over seeds; and over the ten scenes, with
    each seed's mean (over seeds) and each scene's seed-mean (over scenes)."""
    rows = []
    for better, worse in claims:
        a, b = _rs(results, better, budget), _rs(results, worse, budget)
        if a is None or b is None:
            continue
        n = min(len(a), len(b))
        a, b = a[:n], b[:n]
        row = {"claim": f"{better} > {worse}", "budget": budget, "seeds": n}
        row["per_scene"] = {
            s: {"diff": float((a[:, j] - b[:, j]).mean()), "p": sign_flip_p(a[:, j] - b[:, j])}
            for j, s in enumerate(SCENES)
        }
        row["over_seeds"] = {
            "diff": float((a.mean(1) - b.mean(1)).mean()),
            "p": sign_flip_p(a.mean(1) - b.mean(1)),
        }
        row["over_scenes"] = {
            "diff": float((a.mean(0) - b.mean(0)).mean()),
            "p": sign_flip_p(a.mean(0) - b.mean(0)),
        }
        rows.append(row)
    return rows


def convergence(record: dict, window: int = 20, share: float = 0.9) -> list[float | None]:
    """Per seed, the paper's measure: the first episode at which the episode return,
    averaged over the last ``window`` episodes, has come ``share`` of the way from its
    first value to its mean over the last 50 episodes up to the largest budget (a seed
    that passed it trained on while the others caught up: those episodes are cut)."""
    out = []
    cap = max(record.get("budgets") or [float("inf")])
    for chunks in record["curve"]:
        chunks = [c for c in chunks if c[0] <= cap + 2] or chunks[:1]
        eps = np.array([c[0] for c in chunks])
        n = np.array([c[1] for c in chunks], float)
        ret = np.array([c[2] for c in chunks])
        # Per episode approximately: each chunk's mean return for its episodes.
        per_ep = np.repeat(np.divide(ret, np.maximum(n, 1)), n.astype(int))
        at = np.repeat(eps, n.astype(int))
        if len(per_ep) < window + 50:
            out.append(None)
            continue
        smooth = np.convolve(per_ep, np.ones(window) / window, mode="valid")
        first, last = smooth[0], per_ep[-50:].mean()
        hit = np.nonzero((smooth - first) >= share * (last - first))[0]
        out.append(float(at[hit[0] + window - 1]) if len(hit) else None)
    return out


def rs_convergence(results: dict, model: str, share: float = 0.9) -> list[int | None]:
    """Per seed, convergence by held-out Rs: the first budget at which the seed's mean
    Rs over the ten scenes reaches ``share`` of its best over the budgets it has."""
    out = []
    for seed in sorted(results.get(model, {}), key=int):
        at = sorted(results[model][seed], key=int)
        mean = [np.mean([results[model][seed][b][sc] for sc in SCENES]) for b in at]
        best = max(mean, default=0.0)
        out.append(next((int(b) for b, m in zip(at, mean, strict=True) if m >= share * best), None))
    return out


def report(out: Path, results: dict, records: dict) -> str:
    budgets = sorted({b for m in results.values() for s in m.values() for b in s}, key=int)
    lines = ["# The paper's models in the paper's data regime", ""]
    for budget in budgets:
        lines += [f"## Rs (%) after {budget} episodes: mean over seeds [lowest, highest]", ""]
        lines.append("| model | seeds | " + " | ".join(SCENES) + " | mean |")
        lines.append("| --- | ---: |" + " ---: |" * (len(SCENES) + 1))
        for model in [*MODELS, *WIDE]:
            rs = _rs(results, model, budget)
            if rs is None:
                continue
            cells = [f"{rs[:, j].mean():.1f} [{rs[:, j].min():.0f}, {rs[:, j].max():.0f}]"
                     for j in range(len(SCENES))]  # fmt: skip
            lines.append(f"| {model} | {len(rs)} | " + " | ".join(cells) + f" | {rs.mean():.1f} |")
        lines.append("")
        rows = tests(results, budget, CLAIMS + WIDE_CLAIMS)
        if rows:
            lines += ["One-sided exact sign-flip tests of the paper's orderings (mean difference "
                      "in points, p):", ""]  # fmt: skip
            lines.append("| claim | seeds | over seeds (mean of 10 scenes) | over the 10 scenes "
                         "(mean of seeds) | scenes where it holds at p <= 0.05 |")  # fmt: skip
            lines.append("| --- | ---: | ---: | ---: | --- |")
            for r in rows:
                held = [s for s, v in r["per_scene"].items() if v["p"] <= 0.05]
                lines.append(
                    f"| {r['claim']} | {r['seeds']} | {r['over_seeds']['diff']:+.1f} "
                    f"(p {r['over_seeds']['p']:.3f}) | {r['over_scenes']['diff']:+.1f} "
                    f"(p {r['over_scenes']['p']:.4f}) | {', '.join(held) or 'none'} |"
                )
            lines.append("")
    lines += ["## Training", "", "| model | seeds | seconds | episodes to convergence "
              "(return curve), per seed | budget at 90% of the best Rs, per seed | "
              "the paper's reading |", "| --- | ---: | ---: | --- | --- | ---: |"]  # fmt: skip
    for model in [*MODELS, *WIDE]:
        rec = records.get(model)
        if rec is None:
            continue
        conv = ", ".join("-" if c is None else f"{c:.0f}" for c in convergence(rec))
        by_rs = ", ".join("-" if c is None else f"{c}" for c in rs_convergence(results, model))
        lines.append(f"| {model} | {len(rec['seeds'])} | {rec['train_seconds']:.0f} | {conv} | "
                     f"{by_rs} | {PAPER_CONVERGENCE.get(model, '-')} |")  # fmt: skip
    m = next(iter(records.values()))["machine"] if records else machine()
    speed = m.get("matmul_gflops")
    lines += ["", f"Machine: {m['cpu']}, {m['cores']} cores, f32 matmul {speed} GFLOP/s"]
    return "\n".join(lines) + "\n"


def figure(results: dict, path: Path) -> None:
    """``path``: density-5, dynamic-5 and the mean of the ten scenes; beside it,
    ``<stem>-scenes.png``: each of the ten scenes and the mean."""
    mean = ("mean of the ten scenes", list(range(len(SCENES))))
    few = [(s, [SCENES.index(s)]) for s in ("density-5", "dynamic-5")] + [mean]
    _figure(results, few, 1, path, dpi=110)
    every = [(s, [i]) for i, s in enumerate(SCENES)] + [mean]
    _figure(results, every, 2, path.with_name(f"{path.stem}-scenes{path.suffix}"), dpi=80)


def _figure(results: dict, panels: list, rows: int, path: Path, dpi: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncols = -(-len(panels) // rows)
    fig, axes = plt.subplots(rows, ncols, figsize=(4.3 * ncols, 3.8 * rows), sharey=True,
                             squeeze=False)  # fmt: skip
    axes = axes.ravel()
    for ax in axes[len(panels) :]:
        ax.set_visible(False)
    for ax, (title, cols) in zip(axes, panels, strict=False):
        for model in [*MODELS, *WIDE]:
            budgets = sorted({b for s in results.get(model, {}).values() for b in s}, key=int)
            xs, mid, lo, hi = [], [], [], []
            for b in budgets:
                rs = _rs(results, model, b)
                v = rs[:, cols].mean(axis=1)
                xs.append(int(b))
                mid.append(v.mean())
                lo.append(v.min())
                hi.append(v.max())
            if xs:
                (line,) = ax.plot(xs, mid, marker="o", label=model)
                ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.07)
        ax.set_xscale("log")
        ticks = sorted({int(b) for m in results.values() for s in m.values() for b in s})
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_title(title)
        ax.set_xlabel("training episodes")
        ax.grid(alpha=0.3)
    for ax in axes[::ncols]:
        ax.set_ylabel("Rs (%): mean over seeds, band lowest to highest")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=[*MODELS, *WIDE])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--episodes", type=int, nargs="+", default=[100, 200, 400],
                    help="export each seed's actor as it passes these")  # fmt: skip
    ap.add_argument("--suite-episodes", type=int, default=200, help="the first N of each suite")
    ap.add_argument("--save-every", type=float, default=600.0, metavar="S",
                    help="checkpoint each model's training every S seconds; a run started "
                         "again goes on from its newest checkpoint")  # fmt: skip
    ap.add_argument(
        "--stop-after",
        type=float,
        default=None,
        metavar="S",
        help="checkpoint and stop S seconds after the start (run again to go on)",
    )
    ap.add_argument("--report", action="store_true", help="train nothing: evaluate and report")
    ap.add_argument("--out", default="results/paper-protocol")
    ap.add_argument("--figure", default="results/figures/paper-protocol.png")
    args = ap.parse_args(argv)
    if args.seeds < 1 or min(args.episodes) < 1 or args.suite_episodes < 1:
        ap.error("--seeds, --episodes and --suite-episodes must be >= 1")
    if args.save_every < 0 or (args.stop_after is not None and args.stop_after < 0):
        ap.error("--save-every and --stop-after must be >= 0")
    out = Path(args.out)
    deadline = None if args.stop_after is None else time.time() + args.stop_after
    records = {}
    for model in args.models:
        if args.report:
            break
        try:
            record = train_model(model, list(range(args.seeds)), args.episodes, out,
                                 save_every_s=args.save_every, deadline=deadline)  # fmt: skip
        except (config_lib.ConfigError, checkpoint.CheckpointError) as err:
            print(f"error: {model}: {err}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print(f"interrupted: {model} goes on from its last checkpoint when the same "
                  "command runs again", file=sys.stderr)  # fmt: skip
            return 130
        if record is None:
            print("stopped before the last budget: the same command goes on", flush=True)
            return 0
        records[model] = record
        print(f"{model}: {record['train_seconds']:.0f} s", flush=True)
    for model in [*MODELS, *WIDE]:
        if model not in records and (out / model / "train.json").is_file():
            records[model] = json.loads((out / model / "train.json").read_text())
    results_path = out / "results.json"
    cache = json.loads(results_path.read_text())["rs"] if results_path.is_file() else {}
    t0 = time.perf_counter()
    results = evaluate_exports(out, [m for m in [*MODELS, *WIDE] if (out / m).is_dir()],
                               args.suite_episodes, cache)  # fmt: skip
    budgets = sorted({b for m in results.values() for s in m.values() for b in s}, key=int)
    record = {
        "rs": results,
        "suite_episodes": args.suite_episodes,
        "tests": {b: tests(results, b, CLAIMS + WIDE_CLAIMS) for b in budgets},
        "convergence": {m: convergence(r) for m, r in records.items()},
        "rs_convergence": {m: rs_convergence(results, m) for m in results},
        "evaluation_seconds": time.perf_counter() - t0,
        "machine": machine(),
    }
    out.mkdir(parents=True, exist_ok=True)
    results_path.write_text(json.dumps(record, indent=2))
    text = report(out, results, records)
    (out / "results.md").write_text(text)
    figure(results, Path(args.figure))
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
