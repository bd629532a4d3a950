"""Training: the compiled program (`Trainer`), the run loop around it (`train`), its
run folder, sinks, checkpoints and stop rules, and several processes
(`navjax.training.distributed`).

    from navjax.training import train
    result = train(cfg, seeds=[0, 1], run_dir="runs/mine")
"""

from navjax.training.compiled import (
    INIT_COMPILER_OPTIONS,
    num_chunks,
    over_seeds,
    programs,
    seed_state,
)
from navjax.training.errors import BadInput, Diverged, Interrupted, RunError, WriteFailed
from navjax.training.evaluations import eval_width, heldout
from navjax.training.loop import KEEP_CHECKPOINTS, RunResult, train
from navjax.training.records import first_nonfinite, stop_reason, summarise_chunk
from navjax.training.run_dir import LOCK_FILE, RUN_FILE, RunLock, read_seeds, seed_dir
from navjax.training.sinks import (
    JsonlSink,
    ProgressBar,
    RunInfo,
    Sink,
    TensorBoardSink,
    default_sinks,
)
from navjax.training.trainer import COUNTS, RunnerState, Trainer, make_train

__all__ = [
    "COUNTS",
    "INIT_COMPILER_OPTIONS",
    "KEEP_CHECKPOINTS",
    "LOCK_FILE",
    "RUN_FILE",
    "BadInput",
    "Diverged",
    "Interrupted",
    "JsonlSink",
    "ProgressBar",
    "RunError",
    "RunInfo",
    "RunLock",
    "RunResult",
    "RunnerState",
    "Sink",
    "TensorBoardSink",
    "Trainer",
    "WriteFailed",
    "default_sinks",
    "eval_width",
    "first_nonfinite",
    "heldout",
    "make_train",
    "num_chunks",
    "over_seeds",
    "programs",
    "read_seeds",
    "seed_dir",
    "seed_state",
    "stop_reason",
    "summarise_chunk",
    "train",
]
