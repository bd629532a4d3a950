"""When each of a run's programs compiled, and when its chunks ended: one run of
configs/fast.yaml for 4 chunks, no evaluations. Run it inside the checkout to measure
(navjax is imported from the working directory), with an empty compilation cache:

    NAVJAX_CACHE_DIR=$(mktemp -d) \
        python -c "exec(open('results/speed/pool/phases.py').read())" RUN_DIR

Prints each program's `navjax.ahead` clock (seconds from this script's start: asked,
began, lowered, compiled), then each chunk's `time_s` (from the runner's start)."""

import json
import sys
import time

T0 = time.perf_counter()
from navjax import config as config_lib  # noqa: E402
from navjax import training  # noqa: E402
from navjax.training import compiled  # noqa: E402
from navjax.xla import configure_cpu  # noqa: E402

configure_cpu()
overrides = [f"run_dir={sys.argv[1]}", "train.total_env_steps=64000", "train.heldout_every=0"]
overrides += ["train.target_success=0", "train.eval_episodes=0"]
cfg = config_lib.load("configs/fast.yaml", overrides)
r = training.train(cfg, progress=False, say=lambda *a: None)
for known in compiled._AHEAD.values():
    for a in known.values():
        t = a.times
        print(getattr(a.jitted, "name", a.jitted), {k: round(v - T0, 2) for k, v in t.items()})
for line in open(r.run_dir / "metrics.jsonl"):
    m = json.loads(line)
    print(m.get("chunk"), round(m.get("time_s", 0), 2))
