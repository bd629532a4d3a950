"""One SAC update of configs/fast.yaml (a batch sampled from the replay, as the chunk
does it), compiled alone: its compile seconds, its XLA kernels, and the kernels by the
name XLA gives their fusion.

    NAVJAX_COMPILATION_CACHE=0 python results/speed/pool/update_kernels.py
"""

import collections
import re
import time

import jax

from navjax import config as config_lib
from navjax.spec import resolve
from navjax.training.trainer import Trainer
from navjax.xla import configure_cpu


def main() -> None:
    configure_cpu()
    trainer = Trainer(resolve(config_lib.load("configs/fast.yaml")))
    rs = jax.eval_shape(lambda: trainer.init(jax.random.key(0)))
    key = jax.ShapeDtypeStruct((), jax.random.key(0).dtype)

    def update(agent, buffer, k):
        return trainer.agent.update(agent, trainer.buffer.sample(buffer, k).experience, k)

    lowered = jax.jit(update).trace(rs.agent, rs.buffer, key).lower()
    t = time.perf_counter()
    text = lowered.compile().as_text() or ""
    print(f"compile {time.perf_counter() - t:.2f} s, kernels {text.count(' fusion(')}")
    print(f"parameter arrays: actor {len(jax.tree.leaves(rs.agent.actor))}, "
          f"critics {len(jax.tree.leaves(rs.agent.critic))}")  # fmt: skip
    names = collections.Counter(
        re.sub(r"[.\d]+$", "", m.group(1)) for m in re.finditer(r"%(\S+) = \S+ fusion\(", text)
    )
    for name, n in names.most_common(8):
        print(f"{n:4d} {name}")


if __name__ == "__main__":
    main()
