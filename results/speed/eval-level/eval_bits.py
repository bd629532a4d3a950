"""Whether XLA's level 1 flies evaluations as level 3 (the default) does: four shipped
policies, 100 episodes each of three scenes, every result compared element by element.

    NAVJAX_COMPILATION_CACHE=0 python results/speed/eval-level/eval_bits.py
"""

import jax
import numpy as np

import navjax
from navjax.env import SUCCESS
from navjax.evaluation import rollouts
from navjax.xla import configure_cpu

RUNS = [
    "results/default-run",
    "results/policies/ours-seed0",
    "results/policies/generalist-gru-seed0",
    "results/policies/sac-seed0",
]


def main() -> None:
    configure_cpu()
    for run_dir in RUNS:
        policy = navjax.load_policy(run_dir)
        for scene in ["density-5", "dynamic-5", "wall-clutter"]:
            env, params = navjax.make_env(scene, state_space=policy.state_space)
            run = rollouts._batch_runner(env, int(params.max_steps), False, False).__wrapped__
            keys = jax.random.split(rollouts.eval_key(7), 100)
            outs = []
            for level in (1, 3):
                f = jax.jit(run, compiler_options={"xla_backend_optimization_level": level})
                out = f(rollouts._program_arg(policy), keys, params)
                outs.append(jax.tree.map(np.asarray, out))
            diff = {k: int(np.sum(outs[0][k] != outs[1][k])) for k in outs[0]}
            diff = {k: n for k, n in diff.items() if n}
            rs = (outs[0]["outcome"] == SUCCESS).mean()
            print(run_dir, scene, f"DIFF {diff}" if diff else "same", "Rs", rs)


if __name__ == "__main__":
    main()
