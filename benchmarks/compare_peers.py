"""navjax against its peers: Stable-Baselines3 SAC (PyTorch) and SBX SAC (JAX), trained
on `navjax.gym`, and navjax's default, on the same machine for the same wall-clock
budget, scored the same way.

    pip install -e ".[compare]"      # stable-baselines3, sbx-rl, torch (CPU)
    python benchmarks/compare_peers.py --budget 450 --seeds 0 1 2
    python benchmarks/compare_peers.py --setups sb3-1 sb3-8 sb3-32 --seeds 0   # a screen

Every run is a process of its own started from this script, so imports and
compilation count, and runs alternate (seed by seed, each setup in turn), so a slow
spell of the machine falls on all of them. Each run is scored on the same held-out
episodes as navjax's trainer scores itself (``train.heldout_episodes`` episodes of
``train.eval_scenario`` drawn from ``eval_key(train.heldout_seed)``, the fast
recipe's 200): its deterministic policy (the mean action) flies them every
``--eval-every`` seconds of training. A peer's clock stops while it is evaluated (its
evaluation runs its policy on the host, step by step); navjax's clock does not (its
evaluation is part of the training command), which can only favour the peers. A run
stops at its budget or once it reaches held-out Rs 95%, the level navjax's default stops
at.

The peers get navjax's default hyperparameters where they have them: 2 x 64 networks,
Adam 1e-3, batch 256, gamma 0.99, tau 0.005, 5-step returns, 5,000 random steps before
learning, a 1 M-transition buffer, automatic entropy tuning towards -2, and the same
environment (observation, reward with its dynamic schedule over the episodes ended,
the same E_max). The setups differ in environments and gradient steps per vector step:

The first seed runs every setup; the later seeds only navjax and, of each library's
setups, the one that did best in it (``--all-seeds`` runs them all). ``--merge`` adds the
runs of earlier ``peers.json`` files to the table and the figure.

    sb3-1    SB3, 1 environment, 1 gradient step per step (SB3's default ratio)
    sb3-8    SB3, 8 environments, 2 gradient steps per vector step (1 per 4 env steps)
    sb3-32   SB3, 32 environments, 2 gradient steps per vector step (navjax's ratio)
    sb3-32-own  as sb3-32 with SB3's own SAC defaults instead of navjax's (2 x 256,
             Adam 3e-4, 1-step returns, 100 random steps): what the hyperparameters give
    sbx-1    SBX, 1 environment, 1 gradient step per step
    sbx-8    SBX, 8 environments, 2 gradient steps per vector step
    sbx-32   SBX, 32 environments, 2 gradient steps per vector step
    navjax   python -m navjax.train --config configs/fast.yaml, its own held-out evaluation

Writes ``OUT/peers.json`` (every run, the machine, its matmul GFLOP/s), ``OUT/peers.md``
(median [min, max] over seeds of the seconds to held-out Rs 90% and 95%, env-steps/s,
updates/s, final held-out Rs) and ``OUT/peers.png`` (held-out Rs against wall-clock).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
LEVELS = (90, 95)
STOP_AT = 95.0
SETUPS = {
    "sb3-1": ("sb3", 1, 1),
    "sb3-8": ("sb3", 8, 2),
    "sb3-32": ("sb3", 32, 2),
    "sb3-32-own": ("sb3", 32, 2),
    "sbx-1": ("sbx", 1, 1),
    "sbx-8": ("sbx", 8, 2),
    "sbx-32": ("sbx", 32, 2),
    "navjax": ("navjax", 32, 2),
}
T0_VAR = "NAVJAX_PEER_T0"


# ----------------------------------------------------------------------------- worker


def make_sb3_vec_env(num_envs: int, seed: int, overrides: dict):
    """`navjax.gym.NavJaxVectorEnv` behind Stable-Baselines3's VecEnv interface: SB3's
    auto-reset (the finished episode's last observation in ``terminal_observation``,
    ``TimeLimit.truncated`` for a timeout)."""
    import numpy as np
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    from navjax.gym import NavJaxVectorEnv

    class NavJaxSB3VecEnv(VecEnv):
        def __init__(self):
            self.venv = NavJaxVectorEnv(num_envs, "train", **overrides)
            super().__init__(
                num_envs, self.venv.single_observation_space, self.venv.single_action_space
            )
            self._seed = seed
            self._actions = None

        def reset(self):
            obs, _ = self.venv.reset(seed=self._seed)
            self._seed = None
            return obs

        def step_async(self, actions):
            self._actions = np.asarray(actions, np.float32).reshape(self.num_envs, -1)

        def step_wait(self):
            obs, reward, terminated, truncated, info = self.venv.step(self._actions)
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = info["final_obs"][i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
                infos[i]["outcome"] = str(info["outcome"][i])
            return obs, reward.astype(np.float32), done, infos

        def close(self):
            pass

        def get_attr(self, attr_name, indices=None):
            return [getattr(self.venv, attr_name, None)] * len(self._idx(indices))

        def set_attr(self, attr_name, value, indices=None):
            pass

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [None] * len(self._idx(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._idx(indices))

        def _idx(self, indices):
            if indices is None:
                return range(self.num_envs)
            return [indices] if isinstance(indices, int) else list(indices)

    return NavJaxSB3VecEnv()


def worker(args) -> int:
    t0 = float(os.environ.get(T0_VAR, time.time()))
    import navjax
    from navjax import config as config_lib
    from navjax.env import NavEnv
    from navjax.evaluate import eval_key, metrics, run_scenes_host
    from navjax.evaluation import suites

    lib, num_envs, grad_steps = SETUPS[args.worker]
    cfg = config_lib.load(None)
    overrides = config_lib.env_overrides(cfg)
    t = cfg.train
    _, params = navjax.make_env(t.eval_scenario, **overrides)
    heldout = suites._draw(
        NavEnv(), params, eval_key(t.heldout_seed), t.heldout_episodes, 1000, "heldout", 0
    )
    eval_params = heldout.params_for(params.state_space)
    env = make_sb3_vec_env(num_envs, args.seed, overrides)
    if lib == "sb3":
        import torch
        from stable_baselines3 import SAC

        torch.manual_seed(args.seed)
        extra = {"device": "cpu"}
    else:
        from sbx import SAC

        extra = {}
    a = cfg.agent
    hyper = dict(
        learning_rate=a.actor_lr,
        buffer_size=a.buffer_size,
        learning_starts=t.learning_starts,
        batch_size=a.batch_size,
        tau=a.tau,
        gamma=a.gamma,
        n_steps=a.n_step,
        target_entropy=a.target_entropy,
        policy_kwargs={"net_arch": list(a.hidden)},
    )
    if args.worker.endswith("-own"):
        hyper = {}  # the library's own SAC defaults
    model = SAC(
        "MlpPolicy",
        env,
        train_freq=1,
        gradient_steps=grad_steps,
        seed=args.seed,
        verbose=0,
        **hyper,
        **extra,
    )
    from stable_baselines3.common.callbacks import BaseCallback

    record = {"curve": [], "eval_seconds": 0.0}
    start_clock = time.time() - t0  # imports, the held-out draw, the model's set-up

    def clock() -> float:
        return time.time() - t0 - record["eval_seconds"]

    def score() -> float:
        e0 = time.time()

        def predict(obs):
            return model.predict(obs, deterministic=True)[0]

        res = run_scenes_host(predict, NavEnv(), eval_params, heldout.scenes)
        rs = metrics(res["outcome"], res["length"], res["path_length"])["Rs"]["value"]
        record["eval_seconds"] += time.time() - e0
        return rs

    class Clock(BaseCallback):
        def __init__(self):
            super().__init__()
            self.next_eval = None

        def _on_step(self) -> bool:
            now = clock()
            if self.next_eval is None:  # the first step: evaluations from here on
                self.next_eval = now + args.eval_every
            if now < self.next_eval and now < args.budget:
                return True
            rs = score()
            record["curve"].append(
                (now, int(self.model.num_timesteps), rs, int(getattr(self.model, "_n_updates", 0)))
            )
            self.next_eval = now + args.eval_every
            return now < args.budget and rs < STOP_AT

    model.learn(total_timesteps=10**9, callback=Clock(), progress_bar=False)
    curve = record["curve"]
    train_s = curve[-1][0] - start_clock if curve else 0.0
    out = {
        "setup": args.worker,
        "library": lib,
        "num_envs": num_envs,
        "gradient_steps": grad_steps,
        "seed": args.seed,
        "startup_s": start_clock,
        "heldout_curve": [(c[0], c[1], c[2]) for c in curve],
        "env_steps": curve[-1][1] if curve else 0,
        "updates": curve[-1][3] if curve else 0,
        "train_seconds": train_s,
        "eval_seconds": record["eval_seconds"],
        "final_Rs": curve[-1][2] if curve else None,
        "versions": _versions(lib),
    }
    Path(args.out).write_text(json.dumps(out))
    return 0


def _versions(lib: str) -> dict:
    from importlib.metadata import version

    names = ["navjax", "jax", "gymnasium"] + (
        ["stable_baselines3", "torch"] if lib == "sb3" else ["sbx-rl", "stable_baselines3", "flax"]
    )
    return {n: version(n) for n in names}


# ----------------------------------------------------------------------------- driver


def run_peer(setup: str, seed: int, work: Path, args) -> dict:
    out = work / f"{setup}-seed{seed}.json"
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--worker",
        setup,
        "--seed",
        str(seed),
        "--budget",
        str(args.budget),
        "--eval-every",
        str(args.eval_every),
        "--out",
        str(out),
    ]
    env = dict(os.environ, **{T0_VAR: repr(time.time())})
    env["NAVJAX_COMPILATION_CACHE"] = "0"
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise SystemExit(f"error: {setup} seed {seed} exited {proc.returncode}: {last}")
    row = json.loads(out.read_text())
    row["wall_s"] = wall
    return _finish(row)


def run_navjax(seed: int, work: Path, args) -> dict:
    from time_to_success import run_one

    class A:  # the options time_to_success's runner reads
        heldout_every = None
        heldout_episodes = 200
        target = 95
        warm_cache = False
        set = [f"train.time_budget_s={args.budget}"]

    row = run_one(str(ROOT / "configs" / "fast.yaml"), seed, work, A, label="navjax")
    run = work / f"navjax-seed{seed}"
    records = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    summary = json.loads((run / "summary.json").read_text())
    row.update(
        setup="navjax",
        library="navjax",
        num_envs=32,
        gradient_steps=2,
        env_steps=summary["env_steps"],
        updates=sum(r.get("updates", 0) for r in records),
        train_seconds=summary["train_seconds"],
        eval_seconds=row.get("heldout_evaluation_s"),
        final_Rs=row["heldout_curve"][-1][2] if row["heldout_curve"] else None,
    )
    return _finish(row)


def _finish(row: dict) -> dict:
    curve = row["heldout_curve"]
    row["seconds_to"] = {
        str(level): next((s for s, _, rs in curve if rs >= level), None) for level in LEVELS
    }
    secs = row["train_seconds"] or float("nan")
    row["env_steps_per_s"] = row["env_steps"] / secs
    row["updates_per_s"] = row["updates"] / secs
    return row


def keep_best(rows: list[dict], setups: list[str]) -> list[str]:
    """``setups`` with, of each peer library's, only the best of the first seed's runs:
    the soonest to held-out Rs 90%, or failing that the highest final held-out Rs."""
    keep = list(setups)
    for lib in ("sb3", "sbx"):
        runs = [r for r in rows if r["library"] == lib]
        if len(runs) < 2:
            continue
        best = min(
            runs,
            key=lambda r: (
                r["seconds_to"]["90"] if r["seconds_to"]["90"] is not None else float("inf"),
                -(r["final_Rs"] or 0.0),
            ),
        )["setup"]
        print(f"{lib} setup kept for the other seeds: {best}", flush=True)
        keep = [s for s in keep if SETUPS[s][0] != lib or s == best]
    return keep


def _spread(values, fmt="{:.0f}") -> str:
    got = [v for v in values if v is not None]
    if not got:
        return "never"
    text = fmt.format(statistics.median(got)) if len(got) == len(values) else "-"
    if len(got) < len(values):
        text = f"{len(values) - len(got)} of {len(values)} never"
        return text + (f"; others {fmt.format(min(got))}-{fmt.format(max(got))}" if got else "")
    return f"{text} [{fmt.format(min(got))}, {fmt.format(max(got))}]"


def table(rows: list[dict], budget: float) -> str:
    lines = [
        "| setup | seeds | to held-out 90% (s) | to held-out 95% (s) | env-steps/s | "
        "updates/s | final held-out Rs (%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for setup in dict.fromkeys(r["setup"] for r in rows):
        sel = [r for r in rows if r["setup"] == setup]
        lines.append(
            f"| {setup} | {len(sel)} | "
            f"{_spread([r['seconds_to']['90'] for r in sel])} | "
            f"{_spread([r['seconds_to']['95'] for r in sel])} | "
            f"{_spread([r['env_steps_per_s'] for r in sel], '{:,.0f}')} | "
            f"{_spread([r['updates_per_s'] for r in sel], '{:,.0f}')} | "
            f"{_spread([r['final_Rs'] for r in sel], '{:.1f}')} |"
        )
    lines.append(f"\n(budget {budget:.0f} s a run; 'never': not within it)")
    return "\n".join(lines)


def ratios(rows: list[dict]) -> list[str]:
    """Each setup's median seconds to held-out Rs 90% over navjax's. A run that never
    got there counts as its budget, so a setup with such runs gets a lower bound (>=)."""

    def median_to_90(setup):
        sel = [r for r in rows if r["setup"] == setup]
        vals = [r["seconds_to"]["90"] for r in sel]
        missed = any(v is None for v in vals)
        vals = [r["budget"] if v is None else v for v, r in zip(vals, sel, strict=True)]
        return statistics.median(vals), missed

    if not any(r["setup"] == "navjax" for r in rows):
        return []
    base, base_missed = median_to_90("navjax")
    if base_missed:
        return ["navjax missed held-out Rs 90% in some seed: no ratios"]
    out = []
    for setup in dict.fromkeys(r["setup"] for r in rows):
        if setup != "navjax":
            m, missed = median_to_90(setup)
            out.append(
                f"{setup}: {'>= ' if missed else ''}{m / base:.1f}x navjax's median seconds "
                "to held-out Rs 90%"
            )
    return out


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib
    from time_to_success import latest_known

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, setup in enumerate(dict.fromkeys(r["setup"] for r in rows)):
        sel = [r for r in rows if r["setup"] == setup and r["heldout_curve"]]
        top = max(r["heldout_curve"][-1][0] for r in sel)
        grid = np.linspace(0, top, 300)
        # The latest figure known at each moment; after a run stopped, its last.
        ys = np.array([latest_known(r["heldout_curve"], grid, after_end=True) for r in sel])
        colour = f"C{i}"
        with warnings.catch_warnings():  # before every seed's first evaluation: NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            mid, lo, hi = np.nanmedian(ys, 0), np.nanmin(ys, 0), np.nanmax(ys, 0)
        ax.plot(grid, mid, color=colour, label=f"{setup} ({len(sel)} seeds)")
        ax.fill_between(grid, lo, hi, color=colour, alpha=0.2)
    for level in LEVELS:
        ax.axhline(level, color="grey", lw=0.6, ls="--")
    ax.set(xlabel="seconds from the command's start", ylabel="held-out Rs (%)", ylim=(0, 100))
    ax.set_title("held-out Rs against wall-clock (median, band: min-max over seeds)")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--setups", nargs="+", default=["navjax", "sb3-1", "sb3-8", "sb3-32", "sbx-32"])
    ap.add_argument(
        "--all-seeds",
        action="store_true",
        help="run every setup for every seed (default: after the first seed, only the best "
        "setup of each library)",
    )
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--budget", type=float, default=450.0, help="seconds of training a run")
    ap.add_argument("--eval-every", type=float, default=15.0, help="peer evaluation period (s)")
    ap.add_argument("--out", default=str(ROOT / "results" / "peers"))
    ap.add_argument("--merge", nargs="*", default=[], help="peers.json files of earlier runs")
    ap.add_argument(
        "--worker", choices=[s for s in SETUPS if s != "navjax"], help=argparse.SUPPRESS
    )
    ap.add_argument("--seed", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        return worker(args)
    bad = [s for s in args.setups if s not in SETUPS]
    if bad:
        ap.error(f"unknown setup {bad[0]!r}; valid: {', '.join(SETUPS)}")
    if args.budget <= 0 or args.eval_every <= 0:
        ap.error("--budget and --eval-every must be > 0")
    if any(SETUPS[s][0] != "navjax" for s in args.setups):
        missing = [m for m in ("stable_baselines3", "torch", "sbx") if _absent(m)]
        if missing:
            print(
                f"error: {missing[0]} is not installed: pip install -e '.[compare]'",
                file=sys.stderr,
            )
            return 2
    from navjax.xla import matmul_gflops

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    machine = {"cpu": _cpu(), "cores": os.cpu_count(), "matmul_gflops": matmul_gflops()}
    print(
        f"machine: {machine['cpu']}, {machine['cores']} cores, "
        f"f32 matmul {machine['matmul_gflops']:.0f} GFLOP/s",
        flush=True,
    )
    merged, machines = [], [machine]
    for path in args.merge:
        try:
            earlier = json.loads(Path(path).read_text())
            merged += earlier["runs"]
            machines.append(earlier["machine"])
        except (OSError, ValueError, KeyError) as err:
            print(f"error: --merge {path}: not a peers.json ({err})", file=sys.stderr)
            return 2
    rows = []
    with tempfile.TemporaryDirectory(prefix="navjax-peers-") as tmp:
        setups = list(args.setups)
        for n, seed in enumerate(args.seeds):
            if n == 1 and not args.all_seeds:
                setups = keep_best(rows, setups)
            for setup in setups:
                t0 = time.perf_counter()
                if setup == "navjax":
                    row = run_navjax(seed, Path(tmp), args)
                else:
                    row = run_peer(setup, seed, Path(tmp), args)
                row["budget"] = args.budget
                rows.append(row)
                print(
                    f"{setup} seed {seed}: to 90% {row['seconds_to']['90']}, to 95% "
                    f"{row['seconds_to']['95']}, final Rs {row['final_Rs']}, "
                    f"{row['env_steps_per_s']:,.0f} env-steps/s, "
                    f"{row['updates_per_s']:,.0f} updates/s ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
                (out / "peers.json").write_text(
                    json.dumps({"machine": machine, "argv": sys.argv[1:], "runs": rows}, indent=1)
                )
    every = merged + rows
    if merged:
        (out / "peers.json").write_text(
            json.dumps(
                {"machine": machine, "machines": machines, "argv": sys.argv[1:], "runs": every},
                indent=1,
            )
        )
    md = table(every, args.budget) + "\n\n" + "\n".join(ratios(every)) + "\n"
    gflops = ", ".join(f"{m['matmul_gflops']:.0f}" for m in machines)
    md += f"\nmachine: {machine['cpu']}, {machine['cores']} cores, f32 matmul {gflops} GFLOP/s "
    md += "(by command); command: python benchmarks/compare_peers.py "
    md += " ".join(sys.argv[1:]) + "\n"
    (out / "peers.md").write_text(md)
    figure(every, out / "peers.png")
    print(md)
    return 0


def _absent(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is None


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform

    return platform.processor() or platform.machine()


if __name__ == "__main__":
    sys.exit(main())
