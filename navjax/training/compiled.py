"""The compiled programs of a run, the init and the chunk, kept per process and
compiled ahead in threads (`navjax.ahead`), and where the training state lives."""

from __future__ import annotations

import collections
import json
import math
import os
from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from navjax import ahead as ahead_lib
from navjax import config as config_lib
from navjax import stored
from navjax.spec import Spec, resolve
from navjax.training.errors import BadInput
from navjax.training.trainer import Trainer
from navjax.xla import counted, watch_lowerings

watch_lowerings()


_PROGRAMS: collections.OrderedDict = collections.OrderedDict()


_MAX_PROGRAMS = 8


# Each program's compilations ahead (`navjax.ahead`), by argument signature.
_AHEAD: dict[int, dict] = {}


# The init runs once per run: XLA's optimisation level 1 compiles it in about two
# thirds of the time of the default level 3 and gives the same state bit for bit
# (tests/training/test_runner.py checks it); the chunk keeps level 3, which it needs to run fast
# and which decides its floats.
INIT_COMPILER_OPTIONS = {"xla_backend_optimization_level": 1}


class Programs(NamedTuple):
    """A config's trainer and its jitted programs, each over a leading axis of seeds:
    ``init(seeds)``, ``pool(state.key)`` (the episodes of the chunk's resets,
    `Trainer.pool`) and ``chunk(state, pool)``."""

    trainer: Trainer
    init: Callable
    chunk: Callable
    pool: Callable

    def next_chunk(self, rs):
        """The chunk from state ``rs``, its pool drawn first: (state, summary)."""
        return self.chunk(rs, self.pool(rs.key))


def chunk_compiler_options() -> dict | None:
    """The chunk's own XLA options: none (XLA's default level 3), or the level that
    ``NAVJAX_CHUNK_XLA_LEVEL`` names. The tests set 1: at level 0, which they compile
    their other programs at, XLA's CPU backend turned some updates of the two-seed
    smoke chunk into NaN (at levels 1 and 3 the same updates are finite)."""
    level = os.environ.get("NAVJAX_CHUNK_XLA_LEVEL")
    if not level:
        return None
    if level not in ("0", "1", "2", "3"):
        raise BadInput(f"NAVJAX_CHUNK_XLA_LEVEL={level!r}: expected an XLA level, 0 to 3")
    return {"xla_backend_optimization_level": int(level)}


def programs(cfg: config_lib.Config | Spec) -> Programs:
    """The trainer and the jitted (vmapped-over-seeds) programs of a config. Configs
    with the same `navjax.config.program_identity` share them, so a process compiles a
    program once however many runs it makes of it (the trainer is the first such
    config's: read only what decides the program from it)."""
    identity = cfg.identity if isinstance(cfg, Spec) else config_lib.program_identity(cfg)
    key = json.dumps(identity, sort_keys=True)
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key]
    trainer = Trainer(resolve(cfg))
    # Traced once for all processes (`navjax.stored`), compiled once for all (JAX's
    # compilation cache).
    init = stored.Program(
        counted("train.init")(over_seeds(lambda s: trainer.init(jax.random.key(s)))),
        "train.init",
        identity,
        compiler_options=INIT_COMPILER_OPTIONS,
    )
    chunk = stored.Program(
        counted("train.chunk")(over_seeds(trainer.chunk)),
        "train.chunk",
        identity,
        (0,),
        compiler_options=chunk_compiler_options(),
    )
    # The pool's draw, like the init, at level 1: it runs once a chunk, in milliseconds.
    pool = stored.Program(
        counted("train.pool")(over_seeds(trainer.pool)),
        "train.pool",
        identity,
        compiler_options=INIT_COMPILER_OPTIONS,
    )
    _PROGRAMS[key] = Programs(trainer, init, chunk, pool)
    while len(_PROGRAMS) > _MAX_PROGRAMS:
        _, (_, *jitted) = _PROGRAMS.popitem(last=False)
        for f in jitted:
            _AHEAD.pop(id(f), None)
    return _PROGRAMS[key]


def over_seeds(fn: Callable) -> Callable:
    """``fn`` over a leading axis of seeds of all its arguments: vmapped, or for a
    single seed called on their slices (the vmap of one seed takes twice as long to
    trace and compiles a larger program; its floats differ in the last bits, as they do
    with the number of seeds)."""
    batched = jax.vmap(fn)

    def run(*args):
        if jax.tree.leaves(args)[0].shape[0] > 1:
            return batched(*args)
        out = fn(*jax.tree.map(lambda y: y[0], args))
        return jax.tree.map(lambda y: y[None], out)

    return run


def compiled_ahead(jitted, *args) -> ahead_lib.Ahead:
    """``jitted`` (one of `programs`' functions) compiling for ``args`` in a thread, or
    compiled already: once per process for each argument signature."""
    known = _AHEAD.setdefault(id(jitted), {})
    sig = ahead_lib.signature(*args)
    if sig not in known:
        known[sig] = ahead_lib.compile_ahead(jitted, *args)
    return known[sig]


def home(trainer: Trainer | None = None) -> jax.sharding.Sharding:
    """Where a run's training state lives: the default device, committed, or split
    over the trainer's devices when it trains data parallel."""
    split = trainer.sharding() if trainer is not None else None
    if split is not None:
        return split
    device = jax.config.jax_default_device or jax.devices()[0]
    if isinstance(device, str):  # a platform name
        device = jax.devices(device)[0]
    return jax.sharding.SingleDeviceSharding(device)


def num_chunks(cfg: config_lib.Config) -> int:
    iters = math.ceil(cfg.train.total_env_steps / cfg.env.num_envs)
    return math.ceil(iters / cfg.train.iters_per_chunk)


def seed_state(state: Any, i: int) -> Any:
    """Seed i's slice of a vmapped training state."""
    return jax.tree.map(lambda x: x[i], state)
