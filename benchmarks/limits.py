"""Distance to the limit: the learner's update and the environment against the machine.

- Update: XLA's cost analysis of one compiled gradient update (the config's learner,
  batch and width) gives its floating-point operations; a jitted scan of updates on a
  fixed batch gives their time. Achieved GFLOP/s against the measured f32 matmul peak.
- Environment: env-steps/s of one `VecEnv` step of ``--envs`` environments (random
  actions; LiDAR, motion, reward, auto-reset), and its brute-force limit: a step casts
  every beam against every obstacle slot (25 x 150 ray tests on ``train``); XLA's
  count of one ray-circle and one ray-square test times those pairs is the step's
  ray-test work, and the matmul peak over that work the env-steps/s at which the ray
  tests alone would keep the machine busy. (XLA's count of the whole step is printed
  too, but it counts the LiDAR's chunk loop once, not once per chunk.)

    python benchmarks/limits.py
    python benchmarks/limits.py --set agent.hidden=[64,64] agent.batch_size=1024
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
import jax.numpy as jnp  # noqa: E402

from navjax import config  # noqa: E402
from navjax.agents import Transition  # noqa: E402
from navjax.train import make_train  # noqa: E402
from navjax.xla import machine  # noqa: E402


def flops(compiled) -> float:
    """Floating-point operations XLA counts in a compiled program."""
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) else cost
    return float(cost.get("flops", 0.0))


def best_time(fn, *args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return min(times)


def update_limit(cfg, steps: int, repeats: int) -> dict:
    trainer = make_train(cfg)
    agent, b = trainer.agent, cfg.agent.batch_size
    ks = jax.random.split(jax.random.key(0), 5)
    batch = Transition(
        obs=jax.random.normal(ks[0], (b, trainer.obs_size)),
        action=jax.random.uniform(ks[1], (b, 2), minval=-1, maxval=1),
        reward=jax.random.normal(ks[2], (b,)),
        next_obs=jax.random.normal(ks[3], (b, trainer.obs_size)),
        terminal=jnp.zeros(b),
    )
    state = agent.init(ks[4], trainer.obs_size, 2)
    one = jax.jit(agent.update).lower(state, batch, ks[4]).compile()

    @jax.jit
    def many(state, key):
        def body(s, k):
            return agent.update(s, batch, k)[0], None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    seconds = best_time(many, state, ks[4], repeats=repeats) / steps
    per_update = flops(one)
    return {
        "batch_size": b,
        "hidden": list(cfg.agent.hidden),
        "algo": cfg.agent.algo,
        "flops_per_update": per_update,
        "updates_per_s": 1.0 / seconds,
        "gflops": per_update / seconds / 1e9,
    }


def env_limit(cfg, envs: int, steps: int, repeats: int) -> dict:
    cfg = config.load(None, [f"env.num_envs={envs}", f"env.scenario={cfg.env.scenario}"])
    trainer = make_train(cfg)
    venv, params = trainer.venv, trainer.params
    obs, state = venv.reset(jax.random.key(0), params)

    def one_step(state, key):
        k_a, k_s = jax.random.split(key)
        action = jax.random.uniform(k_a, (envs, 2), minval=-1, maxval=1)
        return venv.step(k_s, state, action, params)[1]

    one = jax.jit(one_step).lower(state, jax.random.key(1)).compile()

    @jax.jit
    def many(state, key):
        def body(s, k):
            return one_step(s, k), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    seconds = best_time(many, state, jax.random.key(2), repeats=repeats) / steps
    per_step = flops(one)
    slots = int(params.max_cylinders + params.max_boxes)
    rate = envs / seconds
    circle, square = pair_flops()
    beams = int(params.num_beams)
    brute = beams * (int(params.max_cylinders) * circle + int(params.max_boxes) * square)
    return {
        "num_envs": envs,
        "scenario": cfg.env.scenario,
        "obstacle_slots": slots,
        "beams": beams,
        "xla_flops_per_env_step": per_step / envs,
        "env_steps_per_s": rate,
        "ray_tests_per_s": rate * slots * beams,
        "flops_per_ray_test": {"circle": circle, "square": square},
        "brute_force_flops_per_env_step": brute,
    }


def pair_flops(pairs: int = 1 << 16) -> tuple[float, float]:
    """XLA's floating-point operations of one ray-circle and one ray-box test."""
    from navjax.env.lidar import ray_box, ray_circle

    x = jnp.linspace(0.1, 1.0, pairs)
    circle = jax.jit(ray_circle).lower(x, x, x, x, x).compile()
    square = jax.jit(ray_box).lower(x, x, x, x, x, x, x, x).compile()
    return flops(circle) / pairs, flops(square) / pairs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", nargs="*", default=[], help="config overrides (the learner)")
    ap.add_argument("--envs", type=int, default=4096, help="environments of the env test")
    ap.add_argument("--updates", type=int, default=200, help="updates per timed call")
    ap.add_argument("--env-steps", type=int, default=50, help="steps per timed call")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="results/speed/limits.json")
    args = ap.parse_args(argv)
    try:
        cfg = config.load(None, args.set)
    except config.ConfigError as err:
        ap.error(str(err))
    info = machine()
    peak = info["matmul_gflops"]
    upd = update_limit(cfg, args.updates, args.repeats)
    env = env_limit(cfg, args.envs, args.env_steps, args.repeats)
    print(f"# {info['cpu']}, {info['cores']} cores, f32 matmul {peak} GFLOP/s (the peak here)")
    print(
        f"update ({upd['algo']}, batch {upd['batch_size']}, hidden {upd['hidden']}): "
        f"{upd['flops_per_update'] / 1e6:.1f} MFLOP, {upd['updates_per_s']:,.0f} updates/s, "
        f"{upd['gflops']:.1f} GFLOP/s = {100 * upd['gflops'] / peak:.0f}% of the matmul peak"
    )
    limit = peak * 1e9 / env["brute_force_flops_per_env_step"]
    env["brute_force_limit_env_steps_per_s"] = limit
    print(
        f"env ({env['scenario']}, {env['num_envs']} envs, one device): "
        f"{env['env_steps_per_s']:,.0f} env-steps/s, {env['ray_tests_per_s'] / 1e6:,.0f} M "
        f"ray tests/s ({env['beams']} beams x {env['obstacle_slots']} slots); a test is "
        f"{env['flops_per_ray_test']['circle']:.0f} (circle) / "
        f"{env['flops_per_ray_test']['square']:.0f} (square) FLOP, so a step's ray tests "
        f"are {env['brute_force_flops_per_env_step'] / 1e3:.0f} kFLOP and the peak would "
        f"run {limit:,.0f} env-steps/s: {100 * env['env_steps_per_s'] / limit:.0f}% of that "
        f"(XLA counts {env['xla_flops_per_env_step'] / 1e3:.1f} kFLOP for the whole step)"
    )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    given = sys.argv[1:] if argv is None else argv
    record = {
        "machine": info,
        "command": " ".join(["python benchmarks/limits.py", *given]),
        "update": upd,
        "env": env,
    }
    out.write_text(json.dumps(record, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
