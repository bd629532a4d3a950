"""``python -m navjax.train`` with a fault injected from outside the code, for the fault
tests and the soak: ``python tests/training/faulty_run.py FAULT [train arguments ...]``.

FAULT is one of
  none                     no fault
  fsize=BYTES              RLIMIT_FSIZE: no file may grow past BYTES (a full disk as the
                           process sees it; SIGXFSZ ignored, so writes fail with EFBIG)
  kill@WHERE:N             SIGKILL this process the N-th time it reaches WHERE:
    state-written            a checkpoint's arrays are written, its manifest not yet
    manifest-half            half of a checkpoint's manifest is written
    renamed                  a checkpoint is in place, the older ones not yet removed
    metrics-rewrite          the rewritten metrics.jsonl is written, not yet renamed
  hold-lock=SECONDS        take the run folder's lock (the first train argument) and
                           sleep, as a second process busy with the run would
"""

import os
import resource
import signal
import sys
import time
from pathlib import Path


def kill_at(where: str, n: int) -> None:
    from navjax import storage, training
    from navjax.training import checkpoint

    count = {"k": 0}

    def maybe_kill():
        count["k"] += 1
        if count["k"] == n:
            os.kill(os.getpid(), signal.SIGKILL)

    if where == "state-written":
        real = checkpoint._file_table

        def file_table(folder):
            maybe_kill()
            return real(folder)

        checkpoint._file_table = file_table
    elif where == "manifest-half":
        real_json = storage.write_json_atomic

        def write_json(path, obj):
            if path.name == checkpoint.MANIFEST:
                count["k"] += 1
                if count["k"] == n:
                    import json

                    text = json.dumps(obj)
                    path.with_name(f"{path.name}.tmp-{os.getpid()}").write_text(
                        text[: len(text) // 2]
                    )
                    os.kill(os.getpid(), signal.SIGKILL)
            return real_json(path, obj)

        storage.write_json_atomic = write_json
    elif where == "renamed":
        real_steps = checkpoint.steps

        def steps(run_dir):
            out = real_steps(run_dir)
            if sys._getframe(1).f_code.co_name == "save":
                maybe_kill()
            return out

        checkpoint.steps = steps
    elif where == "metrics-rewrite":
        real_write = training.sinks.write_text

        def write_text(path, text):
            if path.name == "metrics.jsonl":
                count["k"] += 1
                if count["k"] == n:
                    path.with_name(f"{path.name}.tmp-{os.getpid()}").write_text(text)
                    os.kill(os.getpid(), signal.SIGKILL)
            return real_write(path, text)

        training.sinks.write_text = write_text  # as the metrics sink calls it
    else:
        raise SystemExit(f"unknown kill point {where!r}")


def main() -> int:
    fault, args = sys.argv[1], sys.argv[2:]
    if fault.startswith("fsize="):
        limit = int(fault.split("=", 1)[1])
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    elif fault.startswith("hold-lock="):
        from navjax.training import RunLock

        with RunLock(Path(args[0])):
            print("holding", flush=True)
            time.sleep(float(fault.split("=", 1)[1]))
        return 0
    elif fault.startswith("kill@"):
        where, n = fault[len("kill@") :].rsplit(":", 1)
        kill_at(where, int(n))
    elif fault != "none":
        raise SystemExit(f"unknown fault {fault!r}")
    from navjax.train import main as train_main

    return train_main(args)


if __name__ == "__main__":
    from navjax.xla import configure_cpu

    configure_cpu()
    from navjax import shutdown  # as the command ends

    shutdown.exit(main())
