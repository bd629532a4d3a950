"""The episode pool's program at XLA level L (argv[1]): its compile seconds and its run
seconds (min and median of 5) for configs/fast.yaml. Run in the checkout:

    NAVJAX_COMPILATION_CACHE=0 python results/speed/pool/pool_level.py 1
"""

import sys
import time

from navjax.xla import configure_cpu

configure_cpu()

import jax  # noqa: E402

from navjax import config as config_lib  # noqa: E402
from navjax.spec import resolve  # noqa: E402
from navjax.training.trainer import Trainer  # noqa: E402

trainer = Trainer(resolve(config_lib.load("configs/fast.yaml")))
level = int(sys.argv[1])
key = jax.random.key_data(jax.random.key(0))
jitted = jax.jit(trainer.pool, compiler_options={"xla_backend_optimization_level": level})
lowered = jitted.trace(key).lower()
t0 = time.perf_counter()
program = lowered.compile()
compile_s = time.perf_counter() - t0
jax.block_until_ready(program(key))
runs = []
for _ in range(5):
    t0 = time.perf_counter()
    jax.block_until_ready(program(key))
    runs.append(time.perf_counter() - t0)
print(level, "compile", round(compile_s, 2), "run", round(min(runs), 4), round(sorted(runs)[2], 4))
