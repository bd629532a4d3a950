"""The default run's evaluation program for 200 episodes of `train`, as the runner
compiles it (``keys``: each episode's scene drawn inside the program from its key), and
flying 200 scenes drawn before (``scenes``: the suites' program): compile seconds
(wall-clock and CPU) and XLA kernels.

    NAVJAX_COMPILATION_CACHE=0 python results/speed/eval-level/eval_scenes.py keys|scenes
"""

import sys
import time

import jax

import navjax
from navjax.evaluation import rollouts, suites
from navjax.xla import configure_cpu


def main(which: str) -> None:
    configure_cpu()
    policy = navjax.load_policy("results/default-run")
    env, params = navjax.make_env("train", state_space=policy.state_space)
    if which == "keys":
        run = rollouts._batch_runner(env, int(params.max_steps), False, False)
        source = jax.random.split(rollouts.eval_key(2000003), 200)
    else:
        suite = suites.draw("train", 4, 200)
        params = suite.params_for(policy.state_space)
        run = rollouts._batch_runner(env, int(params.max_steps), False, False, True)
        source = suite.scenes
    lowered = run.trace(rollouts._program_arg(policy), source, params).lower()
    t, c = time.perf_counter(), time.process_time()
    compiled = lowered.compile()
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    kernels = (compiled.as_text() or "").count(" fusion(")
    print(f"{which:6s} compile {wall:5.2f} cpu {cpu:5.2f} kernels {kernels}")


if __name__ == "__main__":
    main(sys.argv[1])
