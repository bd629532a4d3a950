"""What stops a run: each failure is one line for the user and an exit status for the
command (`RunError.exit_code`)."""

from __future__ import annotations

from pathlib import Path


class RunError(RuntimeError):
    """A run that cannot start or go on; the message is one line, ``exit_code`` the
    command's exit status."""

    exit_code = 1


class BadInput(RunError):
    """A folder in use, a checkpoint of another run, no usable checkpoint."""

    exit_code = 2


class Diverged(RunError):
    """A loss, the temperature or a parameter became NaN or infinite."""

    exit_code = 3


class WriteFailed(RunError):
    """The run folder could not be written (full disk, unwritable folder, ...)."""

    exit_code = 4


class Interrupted(RunError):
    """Ctrl-C (SIGINT): the run was checkpointed where possible."""

    exit_code = 130


def last_good(run_dir: Path, saved_at: int | None) -> str:
    if saved_at is None:
        return "no checkpoint was written yet"
    return (
        f"the last complete checkpoint is chunk {saved_at}; continue with: "
        f"python -m navjax.train --resume {run_dir}"
    )
