"""Compile configs/fast.yaml's chunk (one seed) with one of its parts left out or
written otherwise: what the chunk costs to compile besides its iterations.

    NAVJAX_COMPILATION_CACHE=0 python results/speed/pool/chunk_variants.py VARIANT

VARIANT: current, carry, nostart, nofinite, nostart-nofinite, nostatecheck,
nometriccheck, zerosum, zerosum-nostack, bare (the start and the loop only) or iteration
(one iteration, no loop).
Prints the trace and lowering seconds, the compile's wall-clock and CPU seconds, and the
XLA kernels and loops of the program."""

import sys
import time

import jax
import jax.numpy as jnp

from navjax import config as config_lib
from navjax.env.reward import reward_coefficients
from navjax.spec import resolve
from navjax.training import finite
from navjax.training.trainer import COUNTS, Trainer
from navjax.xla import configure_cpu

VARIANT = sys.argv[1]


def zero_sums(tree):
    """The state's check as sums of zeros: NaN where any value is not finite."""
    leaves = [x for x in jax.tree.leaves(tree) if jnp.issubdtype(x.dtype, jnp.floating)]
    return jnp.isfinite(sum((x * 0).sum() for x in leaves))


def metric_check(per_iter, updated):
    names = list(per_iter)
    bad = updated & ~jnp.isfinite(jnp.stack([per_iter[k] for k in names]))
    at = jnp.where(bad.any(axis=1), jnp.argmax(bad, axis=1), -1).astype(jnp.int32)
    return {k: at[i] for i, k in enumerate(names)}


def each_alone(per_iter, updated, agent, iters):
    first = {}
    for k, v in per_iter.items():
        bad = updated & ~jnp.isfinite(v)
        first[k] = jnp.where(bad.any(), jnp.argmax(bad), -1).astype(jnp.int32)
    for name, part in finite.state_parts(agent).items():
        first[name] = jnp.where(finite.all_finite(part), -1, iters - 1).astype(jnp.int32)
    return first


def checks(per_iter, updated, agent, iters):
    """The chunk's NaN checks as VARIANT has them."""
    if VARIANT in ("nofinite", "nostart-nofinite"):
        return {}
    if VARIANT == "nostatecheck":
        return metric_check(per_iter, updated)
    if VARIANT == "nometriccheck":
        return FIRST_NONFINITE({}, updated, agent, iters)
    if VARIANT == "zerosum-nostack":
        return each_alone(per_iter, updated, agent, iters)
    return FIRST_NONFINITE(per_iter, updated, agent, iters)


FIRST_NONFINITE = finite.first_nonfinite


class Variant(Trainer):
    def start(self, rs, pool):
        if VARIANT in ("nostart", "nostart-nofinite"):
            return rs, pool
        return super().start(rs, pool)

    def _chunk(self, rs, pool=None):
        if VARIANT == "carry":
            return self._carried(*self.start(rs, pool), self.cfg.train.iters_per_chunk)
        return super()._chunk(rs, pool)

    def _summary(self, rs, per_iter):
        return {} if VARIANT == "bare" else super()._summary(rs, per_iter)


def _carried(self, rs, pool, iters):
    """The statistics summed and the metrics' first non-finite iteration carried through
    the loop, instead of stacked over the iterations and reduced after it."""
    _, _, shapes = jax.eval_shape(self._iteration, rs, pool)
    zeros = jax.tree.map(lambda x: jnp.zeros(x.shape, jnp.float32), shapes)
    metrics = [k for k in shapes if k not in COUNTS and k != "updated"]
    first0 = {k: jnp.full((), -1, jnp.int32) for k in metrics}

    def body(carry, i):
        rs, taken, sums, first = carry
        rs, here, stats = self._iteration(rs, pool.replace(next=taken))
        up = stats["updated"]
        sums = {
            k: sums[k] + (jnp.where(up, stats[k], 0.0) if k in metrics else stats[k]) for k in sums
        }
        first = {
            k: jnp.where((first[k] < 0) & up & ~jnp.isfinite(stats[k]), i, first[k])
            for k in metrics
        }
        return (rs, here.next, sums, first), None

    carry = (rs, pool.next, zeros, first0)
    (rs, _, sums, first), _ = jax.lax.scan(body, carry, jnp.arange(iters))
    n_upd = sums.pop("updated")
    summary = {k: sums.pop(k) for k in COUNTS}
    summary.update({k: v / jnp.maximum(n_upd, 1) for k, v in sums.items()})
    summary["updates"] = n_upd * self.cfg.train.updates_per_iter
    eps = reward_coefficients(rs.episode, self.params)
    summary.update(eps1=eps[0], eps2=eps[1], eps3=eps[2])
    summary.update(env_steps=rs.env_steps, episode=rs.episode)
    for name, part in finite.state_parts(rs.agent).items():
        first[name] = jnp.where(finite.all_finite(part), -1, iters - 1).astype(jnp.int32)
    summary["first_nonfinite"] = first
    return rs, summary


Variant._carried = _carried


def main():
    configure_cpu()
    if VARIANT in ("zerosum", "zerosum-nostack"):
        finite.all_finite = zero_sums
    finite.first_nonfinite = checks
    trainer = Variant(resolve(config_lib.load("configs/fast.yaml")))
    rs = jax.eval_shape(lambda: trainer.init(jax.random.key(0)))
    pool = jax.eval_shape(trainer.pool, rs.key)
    if VARIANT == "iteration":
        fn = jax.jit(lambda s, p: trainer._iteration(s, p))
    else:
        fn = jax.jit(trainer.chunk)
    t0 = time.perf_counter()
    lowered = fn.trace(rs, pool).lower()
    t1 = time.perf_counter()
    c0 = time.process_time()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    cpu = time.process_time() - c0
    text = compiled.as_text() or ""
    print(
        f"{VARIANT:10s} trace+lower {t1 - t0:5.2f}  compile {t2 - t1:5.2f}  cpu {cpu:5.2f}  "
        f"kernels {text.count(' fusion(')}  loops {text.count(' while(')}"
    )


if __name__ == "__main__":
    main()
