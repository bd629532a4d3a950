"""The default run's evaluation program (200 episodes of `train`), compiled with XLA's
default options or at level LEVEL: compile seconds (wall-clock and CPU), one call's
seconds, and Rs on the episodes of eval_key(2000003).

    NAVJAX_COMPILATION_CACHE=0 python results/speed/eval-level/eval_level.py default|LEVEL
"""

import sys
import time

import jax
import numpy as np

import navjax
from navjax.env import SUCCESS
from navjax.evaluation import rollouts
from navjax.xla import configure_cpu


def main(level: str) -> None:
    configure_cpu()
    policy = navjax.load_policy("results/default-run")
    run, args = rollouts.evaluation_program(policy, "train", 200)
    if level != "default":
        options = {"xla_backend_optimization_level": int(level)}
        run = jax.jit(run.__wrapped__, compiler_options=options)
    lowered = run.trace(*args).lower()
    t, c = time.perf_counter(), time.process_time()
    compiled = lowered.compile()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    keys = jax.random.split(rollouts.eval_key(2000003), 200)
    jax.block_until_ready(compiled(args[0], keys, args[2]))
    t = time.perf_counter()
    out = jax.block_until_ready(compiled(args[0], keys, args[2]))
    run_s = time.perf_counter() - t
    rs = float((np.asarray(out["outcome"]) == SUCCESS).mean() * 100)
    print(f"{level:8s} compile {wall:5.2f} cpu {cpu:5.2f} run {run_s:.3f} Rs {rs:.1f}")


if __name__ == "__main__":
    main(sys.argv[1])
