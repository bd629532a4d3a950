"""The seconds a command's process takes to end after its last line: a smoke run of
``python -m navjax.train`` in this process, then Python's own exit, with and without
the garbage collector's objects frozen first (what `navjax.shutdown.exit` does).

    python results/speed/exit/exit_cost.py --rounds 3

Each run is a process of its own; the child writes the Unix time of its last line, and
the parent reads the time the process ended.
"""

import argparse
import gc
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def child(mode: str, run_dir: str, stamp: str) -> None:
    from navjax.xla import configure_cpu

    configure_cpu()
    import navjax.train as train

    args = ["--config", "configs/smoke.yaml", f"run_dir={run_dir}", "--no-progress"]
    status = train.main([*args, "train.total_env_steps=800"])
    if mode == "frozen":
        gc.freeze()
    Path(stamp).write_text(repr(time.time()))
    sys.exit(status)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(*args.child)
    from navjax.xla import matmul_gflops

    got = {"python's exit": [], "frozen first": []}
    for _ in range(args.rounds):
        for label, mode in (("python's exit", "plain"), ("frozen first", "frozen")):
            with tempfile.TemporaryDirectory() as tmp:
                stamp = f"{tmp}/stamp"
                cmd = [sys.executable, __file__, "--child", mode, tmp, stamp]
                subprocess.run(cmd, check=True, capture_output=True)
                ended = time.time()
                got[label].append(ended - float(Path(stamp).read_text()))
    for label, xs in got.items():
        print(f"{label}: {statistics.median(xs):.2f} s [{min(xs):.2f}, {max(xs):.2f}]")
    print(json.dumps({"seconds": got, "matmul_gflops": matmul_gflops()}))


if __name__ == "__main__":
    main()
