"""One process of several that compile one program over all their devices, for the
distributed tests: ``python tests/training/shared_programs.py PORT PROCESSES ID``.
Prints a JSON line: whether the processes share programs, the names of the programs
this process compiled itself (not loaded from the cache, not handed over by process 0),
and the results of the program over all devices and of one on this process's own."""

import json
import sys

import jax
import jax.numpy as jnp
import numpy as np
from jax._src import compiler
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from navjax.training import distributed

port, processes, process_id = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
compiled = []
backend_compile = compiler.backend_compile_and_load


def counted(backend, module, *args, **kwargs):
    compiled.append(str(module.operation.attributes["sym_name"]).strip('"'))
    return backend_compile(backend, module, *args, **kwargs)


compiler.backend_compile_and_load = counted
distributed.initialize(f"localhost:{port}", processes, process_id, timeout=60)
shared = bool(jax.config.jax_share_binary_between_hosts)
mesh = jax.make_mesh((jax.device_count(),), ("d",))
local = np.arange(4, dtype=np.float32) + process_id
x = jax.make_array_from_process_local_data(NamedSharding(mesh, P("d")), local)


def over_all_devices(x):
    return jnp.sum(jnp.sin(x) ** 2)


out = jax.jit(over_all_devices, out_shardings=NamedSharding(mesh, P()))(x)
value = float(distributed.local_value(out))


def on_own_device(x):  # this process's device alone: not process 0's to compile
    return jnp.sum(jnp.cos(x) ** 2)


own = float(jax.jit(on_own_device)(jnp.asarray(local)))
print(json.dumps({"shared": shared, "compiled": compiled, "value": value, "own": own}), flush=True)
jax.distributed.shutdown()
