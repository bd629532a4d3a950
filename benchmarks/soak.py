"""Soak: a training run killed with SIGKILL at many random moments, resumed each time,
must end exactly where a run that was never interrupted ends.

    python benchmarks/soak.py                          # 25 kills of a 300-chunk smoke run
    python benchmarks/soak.py --kills 40 --chunks 500 --out results/soak.json

First an uninterrupted reference run of the smoke config (stretched to --chunks
chunks, a checkpoint after every chunk) in a process of its own; then the same run,
started and killed --kills times at random moments, each time continued with
``python -m navjax.train --resume``, and finally let finish. Kill times are uniform over
a window chosen from the reference's start-up and chunk times, so that the kills fall
in start-up, restore, training, checkpoint writes and metrics rewrites alike. At the end
the two final checkpoints must agree leaf for leaf (actor, critics, optimiser states,
temperature, replay buffer, environments, episode counter, keys), as must the metrics
records, the exported actor and the final evaluation. Figures go to --out.
"""

from __future__ import annotations

import argparse
import json
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import fields
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import jax  # noqa: E402
import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax import config, training  # noqa: E402
from navjax.training import checkpoint  # noqa: E402
from navjax.xla import machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def train_args(chunks: int, run_dir: Path) -> list[str]:
    return [
        "--config",
        str(ROOT / "configs" / "smoke.yaml"),
        "--no-progress",
        f"run_dir={run_dir}",
        "name=soak",
        f"train.total_env_steps={400 * chunks}",
        "train.checkpoint_every=1",
        "train.eval_episodes=100",
    ]


def launch(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "navjax.train", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def phase(run_dir: Path, out: str, total: int, resume: bool, pid: int, start: int) -> str:
    """Where the killed process ``pid`` was, as far as its folder and output tell;
    ``start`` is the chunk its run stood at when it was launched."""
    if list((run_dir / "checkpoints").glob(f".tmp-*-{pid}")):
        return "writing a checkpoint"
    if list(run_dir.glob(f"metrics.jsonl.tmp-{pid}")):
        return "rewriting metrics"
    if "run:" not in out:
        return "starting (imports, config)"
    if resume and "resuming after chunk" not in out and "from the beginning" not in out:
        return "restoring a checkpoint"
    steps = checkpoint.steps(run_dir)
    if steps and steps[-1] >= total:
        return "exporting and evaluating"
    metrics = run_dir / "metrics.jsonl"
    done = len(metrics.read_text().splitlines()) if metrics.is_file() else 0
    return "training" if done > start else "compiling or loading the programs"


def state_groups(run_dir: Path) -> dict:
    cfg = config.load(run_dir / "config.yaml")
    init = training.programs(cfg).init
    state = checkpoint.restore(run_dir, jax.eval_shape(init, np.asarray([cfg.seed]))).state
    agent = {f"agent.{f.name}": getattr(state.agent, f.name) for f in fields(state.agent)}
    rest = {f.name: getattr(state, f.name) for f in fields(state) if f.name != "agent"}
    return {**agent, **rest}


def records(run_dir: Path) -> list[dict]:
    return [
        {k: v for k, v in json.loads(x).items() if "time" not in k and "per_s" not in k}
        for x in (run_dir / "metrics.jsonl").read_text().splitlines()
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--kills", type=int, default=25)
    ap.add_argument("--chunks", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0, help="of the kill times")
    ap.add_argument("--work", help="folder for the two runs (default: a temporary one)")
    ap.add_argument("--out", default="results/soak.json")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="navjax-soak-"))
    rng = random.Random(args.seed)

    print(f"reference: {args.chunks} chunks, uninterrupted", flush=True)
    t0 = time.perf_counter()
    p = launch(train_args(args.chunks, work / "reference"))
    out, err = p.communicate()
    ref_s = time.perf_counter() - t0
    if p.returncode != 0:
        print(err, file=sys.stderr)
        return 1
    ref_dir = work / "reference" / "soak"
    recs = [json.loads(x) for x in (ref_dir / "metrics.jsonl").read_text().splitlines()]
    per_chunk = (recs[-1]["time_s"] - recs[0]["time_s"]) / max(len(recs) - 1, 1)
    # Start-up of a resume (imports, tracing, loading the cached programs, restore): a
    # copy of the reference resumed from its next-to-last checkpoint, as the time from
    # its launch to its one chunk, less that chunk.
    probe = work / "probe"
    shutil.copytree(ref_dir, probe)
    shutil.rmtree(probe / "checkpoints" / str(args.chunks))
    before = checkpoint.read_manifest(probe, args.chunks - 1)["elapsed_s"]
    launch(["--resume", str(probe), "--no-progress"]).communicate()
    last = json.loads((probe / "metrics.jsonl").read_text().splitlines()[-1])
    startup = last["time_s"] - before - per_chunk
    # A window whose kills leave, on average, 70% of the run for the kills to cover.
    budget = 0.7 * args.chunks * per_chunk / args.kills  # training seconds per kill
    window = startup + 2 * budget + 1.0
    print(
        f"reference took {ref_s:.1f} s (a resume starts in {startup:.1f} s, "
        f"{per_chunk * 1000:.0f} ms a chunk with its checkpoint); kills uniform in "
        f"[0.2, {window:.1f}] s",
        flush=True,
    )

    soak_dir = work / "soak" / "soak"
    kills, phases, launches = [], {}, 0
    t0 = time.perf_counter()
    while len(kills) < args.kills:
        resume = soak_dir.exists() and (soak_dir / "config.yaml").is_file()
        start = (checkpoint.latest_step(soak_dir) or 0) if resume else 0
        cmd = ["--resume", str(soak_dir), "--no-progress"] if resume else None
        p = launch(cmd or train_args(args.chunks, work / "soak"))
        launches += 1
        delay = rng.uniform(0.2, window)
        try:
            p.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
        out, err = p.communicate()
        if p.returncode == 0:
            print("the run ended before the kill; no more kills possible", flush=True)
            break
        if p.returncode != -signal.SIGKILL:
            print(f"unexpected exit {p.returncode}:\n{err}", file=sys.stderr)
            return 1
        where = phase(soak_dir, out, args.chunks, resume, p.pid, start)
        phases[where] = phases.get(where, 0) + 1
        last = checkpoint.latest_step(soak_dir)
        kills.append({"after_s": round(delay, 3), "phase": where, "latest_checkpoint": last})
        print(f"kill {len(kills):>3} after {delay:5.2f} s: {where} (checkpoint {last})", flush=True)
    p = launch(["--resume", str(soak_dir), "--no-progress"])
    out, err = p.communicate()
    launches += 1
    soak_s = time.perf_counter() - t0
    if p.returncode != 0:
        print(err, file=sys.stderr)
        return 1

    a, b = state_groups(ref_dir), state_groups(soak_dir)
    equal = {}
    for name in a:
        la, lb = jax.tree.leaves(a[name]), jax.tree.leaves(b[name])
        equal[name] = len(la) == len(lb) and all(
            np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
        )
    equal["metrics records"] = records(ref_dir) == records(soak_dir)
    pa, pb = (jax.tree.leaves(navjax.load_policy(d).params) for d in (ref_dir, soak_dir))
    equal["exported actor"] = all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(pa, pb, strict=True)
    )
    ea, eb = (json.loads((d / "summary.json").read_text())["eval"] for d in (ref_dir, soak_dir))
    equal["final evaluation"] = all(ea[k] == eb[k] for k in ("Rs", "Rc", "Rl", "N_step"))
    ok = all(equal.values())
    for name, same in equal.items():
        print(f"  {'equal' if same else 'DIFFERENT':<9} {name}")
    print(
        f"{len(kills)} kills, {launches - 1} resumes, soak {soak_s:.0f} s against {ref_s:.0f} s "
        f"uninterrupted; kills by phase: {phases}; result: {'bit for bit' if ok else 'MISMATCH'}"
    )
    result = {
        "machine": machine(),
        "command": " ".join(["python", "benchmarks/soak.py", *(argv or sys.argv[1:])]),
        "chunks": args.chunks,
        "kills": len(kills),
        "resumes": launches - 1,
        "kills_by_phase": phases,
        "kill_window_s": window,
        "reference_seconds": ref_s,
        "soak_seconds": soak_s,
        "equal": equal,
        "bit_for_bit": ok,
        "kill_log": kills,
    }
    out_path = Path(args.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {out_path}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
