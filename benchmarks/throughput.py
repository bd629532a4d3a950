"""Environment throughput: jitted, vmapped JAX against a plain NumPy loop.

For each batch size the JAX side runs ``jax.jit`` of a ``lax.scan`` of full
`VecEnv` steps (random actions; LiDAR, clearance, kinematics, obstacle motion,
observation, reward and auto-reset all inside) and reports the best of several timed
calls, compilation excluded. The NumPy side runs `NumpyNavEnv` one environment at a
time in a Python loop, with resets. Figures go to stdout and to a JSON file.

    python benchmarks/throughput.py                       # the table in docs/speed.md
    python benchmarks/throughput.py --sizes 1 64 4096 --scenario dynamic-3
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from navjax.xla import configure_cpu

configure_cpu()

import jax  # noqa: E402
import numpy as np  # noqa: E402

import navjax  # noqa: E402
from navjax.xla import machine  # noqa: E402

# The NumPy twin is test code: it lives in tests/.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "env"))
from numpy_twin import NumpyNavEnv  # noqa: E402

DEFAULT_SIZES = (1, 4, 16, 64, 256, 1024, 2048, 4096, 8192, 16384)


def jax_throughput(
    scenario: str, num_envs: int, target_steps: int, repeats: int, overrides, max_devices=None
):
    """Best env-steps/s over ``repeats`` calls of a scan of about ``target_steps``
    env-steps (at least 20 scan steps). The environments are split evenly over as many
    local devices as divide ``num_envs`` (`jax.pmap`; one device per core on a CPU)."""
    env, params = navjax.make_env(scenario, **overrides)
    limit = min(max_devices or jax.local_device_count(), jax.local_device_count())
    devices = max(d for d in range(1, limit + 1) if num_envs % d == 0)
    per_device = num_envs // devices
    venv = navjax.VecEnv(env, per_device)
    length = max(20, target_steps // num_envs)

    def run(state, key):
        def body(state, k):
            k_act, k_step = jax.random.split(k)
            action = jax.random.uniform(k_act, (per_device, 2), minval=-1.0, maxval=1.0)
            _, state, reward, done, _ = venv.step(k_step, state, action, params)
            return state, done.sum()

        state, done = jax.lax.scan(body, state, jax.random.split(key, length))
        return state, done.sum()

    run = jax.pmap(run, devices=jax.local_devices()[:devices], donate_argnums=0)
    reset = jax.pmap(lambda k: venv.reset(k, params)[1], devices=jax.local_devices()[:devices])
    state = reset(jax.random.split(jax.random.key(0), devices))
    t0 = time.perf_counter()
    state, done = run(state, jax.random.split(jax.random.key(1), devices))
    done.block_until_ready()
    compile_s = time.perf_counter() - t0
    best, episodes = 0.0, 0
    for i in range(repeats):
        keys = jax.random.split(jax.random.key(2 + i), devices)
        t0 = time.perf_counter()
        state, done = run(state, keys)
        done.block_until_ready()
        best = max(best, num_envs * length / (time.perf_counter() - t0))
        episodes += int(done.sum())
    return {
        "num_envs": num_envs,
        "devices": devices,
        "scan_length": length,
        "env_steps_per_s": best,
        "first_call_s": compile_s,
        "episodes_ended_per_step": episodes / (repeats * length),
    }


def numpy_throughput(scenario: str, steps: int, overrides) -> float:
    """env-steps/s of `NumpyNavEnv` with random actions and resets."""
    _, params = navjax.make_env(scenario, **overrides)
    env = NumpyNavEnv(params)
    rng = np.random.default_rng(0)
    _, state = env.reset(rng)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, state, _, done, _ = env.step(state, rng.uniform(-1.0, 1.0, 2))
        if done:
            _, state = env.reset(rng)
    return steps / (time.perf_counter() - t0)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--scenario", default="train")
    ap.add_argument("--sizes", type=int, nargs="+", default=list(DEFAULT_SIZES))
    ap.add_argument(
        "--target-steps",
        type=int,
        default=200_000,
        help="env-steps per timed call (scan length = this / num_envs)",
    )
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--numpy-steps", type=int, default=3000)
    ap.add_argument(
        "--box-angle-max",
        type=float,
        default=None,
        help="override the box yaw range (0 for axis-aligned boxes)",
    )
    ap.add_argument(
        "--devices",
        type=int,
        default=None,
        help="use at most this many devices (default: all, one per core)",
    )
    ap.add_argument(
        "--dynamics",
        choices=("kinematic", "mjx"),
        default="kinematic",
        help="the UAV's dynamics (the NumPy loop is kinematic either way)",
    )
    ap.add_argument("--out", default="results/throughput.json")
    args = ap.parse_args(argv)
    overrides = {} if args.box_angle_max is None else {"box_angle_max": args.box_angle_max}
    if args.dynamics != "kinematic":
        overrides["dynamics"] = args.dynamics

    info = machine()
    print(
        f"# {args.scenario}, {info['cpu']}, {info['cores']} cores, jax {info['jax']} "
        f"({info['backend']}), XLA_FLAGS={info['xla_flags']!r}",
        flush=True,
    )
    np_rate = numpy_throughput(args.scenario, args.numpy_steps, overrides)
    print(f"numpy loop, 1 env at a time: {np_rate:,.0f} env-steps/s", flush=True)
    print(
        f"{'num_envs':>9} {'devices':>8} {'env-steps/s':>13} {'x numpy':>9} {'first call s':>13}",
        flush=True,
    )
    rows = []
    for n in args.sizes:
        row = jax_throughput(
            args.scenario, n, args.target_steps, args.repeats, overrides, args.devices
        )
        row["speedup_vs_numpy"] = row["env_steps_per_s"] / np_rate
        rows.append(row)
        print(
            f"{n:>9} {row['devices']:>8} {row['env_steps_per_s']:>13,.0f} "
            f"{row['speedup_vs_numpy']:>9.0f} {row['first_call_s']:>13.1f}",
            flush=True,
        )
    best = max(rows, key=lambda r: r["env_steps_per_s"])
    print(
        f"best: {best['env_steps_per_s']:,.0f} env-steps/s at {best['num_envs']} envs "
        f"({best['speedup_vs_numpy']:.0f}x the NumPy loop)"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        json.dumps(
            {
                "scenario": args.scenario,
                "overrides": overrides,
                "machine": info,
                "numpy_env_steps_per_s": np_rate,
                "jax": rows,
                "best": best,
                "command": " ".join(
                    ["python", "benchmarks/throughput.py", *(argv or sys.argv[1:])]
                ),
            },
            indent=2,
        )
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
