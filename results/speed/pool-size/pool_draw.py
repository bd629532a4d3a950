"""Seconds to draw the episode pool of configs/generalist-ring.yaml at each size given:
the first call (its compilation) and three more, after the machine's f32 matmul speed.

    python results/speed/pool-size/pool_draw.py 512 128 64
"""

import sys
import time

from navjax.xla import configure_cpu, matmul_gflops

configure_cpu()

import jax  # noqa: E402

from navjax import config  # noqa: E402
from navjax.train import make_train  # noqa: E402


def timed(fn, *args) -> float:
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0


print("matmul", matmul_gflops(), flush=True)
for size in [int(s) for s in sys.argv[1:]]:
    trainer = make_train(config.load("configs/generalist-ring.yaml", [f"train.reset_pool={size}"]))
    pool = jax.jit(trainer.pool)
    rs = jax.jit(trainer.init)(jax.random.key(0))
    first = timed(pool, rs.key)
    draws = [timed(pool, jax.random.key_data(jax.random.key(i + 1))) for i in range(3)]
    print(size, trainer.pool_size, "first", round(first, 2), "draws", [round(t, 3) for t in draws])
