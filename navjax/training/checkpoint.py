"""Checkpoints of the whole training state, and how a resume decides which to trust.

The state (networks, optimiser states, temperature, replay buffer, environments,
episode counter, keys) is one pytree of plain arrays (the training state keeps its PRNG
key as raw key data), so a restored run continues bit for bit. One checkpoint is a
folder ``checkpoints/<chunk>/``:

    state/         the arrays, written by orbax (tensorstore; no pickle anywhere)
    navjax.json    the manifest: format, chunk, the run's identity (config and seeds),
                   the per-chunk records so far, the state's tree signature (path,
                   shape and dtype of every leaf), and the size and SHA-256 of every
                   file under state/

Both are written into ``checkpoints/.tmp-<chunk>-<pid>/`` and the folder is renamed into
place only when complete, so a process killed while saving leaves no half checkpoint
under a chunk's name. A resume takes the newest checkpoint whose files all match its
manifest: a truncated, missing or altered file makes it skip that one, with one line
saying why, and fall back to the one before. A checkpoint of another config (state
space, network, algorithm, seeds ...) or of a newer format is refused with one line
naming the difference, never restored into the wrong shapes.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

from navjax import storage

CHECKPOINT_DIR = "checkpoints"


MANIFEST = "navjax.json"


STATE = "state"


# Version of the checkpoint layout and manifest; a newer one is refused.
FORMAT = 1


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used or written; the message is one line saying why."""


class CheckpointMismatch(CheckpointError):
    """A checkpoint of another config, another state layout or a newer format."""


class CheckpointWriteError(CheckpointError):
    """Writing a checkpoint failed (full disk, unwritable folder, ...)."""


@dataclass
class Restored:
    step: int
    state: Any
    meta: dict
    skipped: list[str] = field(default_factory=list)


def signature(tree: Any) -> dict[str, list]:
    """Leaf path -> [shape, dtype] of a pytree of arrays (or ShapeDtypeStructs)."""
    return {
        jax.tree_util.keystr(path): [list(leaf.shape), str(np.dtype(leaf.dtype))]
        for path, leaf in jax.tree_util.tree_leaves_with_path(tree)
    }


def _sha256(path: Path) -> str:
    with path.open("rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _file_table(folder: Path) -> dict[str, list]:
    """Relative path -> [size, sha256] of every file under ``folder``."""
    table = {}
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        table[path.relative_to(folder).as_posix()] = [path.stat().st_size, _sha256(path)]
    return table


def _verify_files(folder: Path, table: dict[str, list]) -> str | None:
    """None if every file of ``table`` is under ``folder`` as recorded, else why not."""
    for rel, (size, digest) in table.items():
        path = folder / rel
        if not path.is_file():
            return f"file {STATE}/{rel} is missing"
        actual = path.stat().st_size
        if actual != size:
            return f"file {STATE}/{rel} is truncated or extended ({actual:,} of {size:,} bytes)"
        if _sha256(path) != digest:
            return f"file {STATE}/{rel} is corrupt (its SHA-256 differs from the manifest)"
    return None


def checkpoint_dir(run_dir: str | Path) -> Path:
    return Path(run_dir).absolute() / CHECKPOINT_DIR


def save(run_dir: str | Path, step: int, state: Any, meta: dict, keep: int = 2) -> Path:
    """Write ``state`` as checkpoint ``step`` (a chunk count) with its manifest.

    ``meta`` is JSON data stored in the manifest (identity, records, ...). The
    checkpoint appears under its chunk's name only once complete; afterwards only the
    newest ``keep`` complete checkpoints are kept. Raises CheckpointWriteError, with
    the checkpoints already written left as they were.
    """
    root = checkpoint_dir(run_dir)
    tmp = root / f"{storage.TMP_PREFIX}{step}-{os.getpid()}"
    final = root / str(step)
    # orbax writes device arrays about twice as fast as the same arrays copied to numpy.
    if any(getattr(x, "is_deleted", lambda: False)() for x in jax.tree.leaves(state)):
        raise RuntimeError("the state to checkpoint was donated to a computation")
    try:
        root.mkdir(parents=True, exist_ok=True)
        _remove_stale_tmp(root)
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        if jax.process_count() > 1:  # this process's share, as numpy (orbax saves the whole)
            _save_npy(tmp / STATE, state)
        else:
            with storage.contained():
                storage.checkpointer().save(tmp / STATE, state)
        manifest = {
            "format": FORMAT,
            "step": int(step),
            **meta,
            "signature": signature(state),
            "files": _file_table(tmp / STATE),
        }
        storage.write_json_atomic(tmp / MANIFEST, manifest)
        if final.exists():  # a checkpoint of the same chunk from an earlier attempt
            shutil.rmtree(final)
        tmp.rename(final)
    except Exception as err:  # orbax and tensorstore raise many kinds
        shutil.rmtree(tmp, ignore_errors=True)
        reason = storage.os_reason(err)
        if reason is None and root.is_dir():
            nbytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state))
            reason = storage.probe_write(root, min(nbytes, storage.PROBE_MAX_BYTES))
        raise CheckpointWriteError(
            f"cannot write checkpoint {step} in {str(root)!r}: {reason or storage.describe(err)}"
        ) from None
    for old in steps(run_dir)[:-keep] if keep else []:
        shutil.rmtree(root / str(old), ignore_errors=True)
    return final


# One run over several processes: each checkpoints its own share of the state, which
# orbax (made to write one global state from all processes together) does not do. The
# share goes to one .npy file per leaf (no pickle), in the order of LEAVES.
LEAVES = "leaves.json"


def _save_npy(folder: Path, state: Any) -> None:
    folder.mkdir()
    paths = []
    for i, (path, leaf) in enumerate(jax.tree_util.tree_leaves_with_path(state)):
        np.save(folder / f"{i}.npy", np.asarray(leaf), allow_pickle=False)
        paths.append(jax.tree_util.keystr(path))
    storage.write_json_atomic(folder / LEAVES, paths)


def _read(folder: Path, item: Any) -> Any:
    """A checkpoint's state, as orbax or `_save_npy` wrote it, in ``item``'s structure."""
    if not (folder / LEAVES).is_file():
        return storage.checkpointer().restore(folder, item)
    paths = json.loads((folder / LEAVES).read_text())
    leaves, treedef = jax.tree_util.tree_flatten_with_path(item)
    if paths != [jax.tree_util.keystr(p) for p, _ in leaves]:
        raise ValueError("its leaves are not those of this state")
    return treedef.unflatten(
        [np.load(folder / f"{i}.npy", allow_pickle=False) for i in range(len(leaves))]
    )


def _remove_stale_tmp(root: Path) -> None:
    """Remove what killed saves left behind (the caller holds the run's lock)."""
    for path in root.glob(f"{storage.TMP_PREFIX}*"):
        shutil.rmtree(path, ignore_errors=True)


def steps(run_dir: str | Path) -> list[int]:
    """Chunk counts of the checkpoint folders of ``run_dir``, ascending (not verified)."""
    root = checkpoint_dir(run_dir)
    if not root.is_dir():
        return []
    return sorted(int(p.name) for p in root.iterdir() if p.name.isdigit() and p.is_dir())


def latest_step(run_dir: str | Path) -> int | None:
    """The newest checkpoint folder's chunk count, or None (not verified)."""
    found = steps(run_dir)
    return found[-1] if found else None


def read_manifest(run_dir: str | Path, step: int) -> dict:
    """The manifest of checkpoint ``step``; CheckpointError if missing or unreadable."""
    path = checkpoint_dir(run_dir) / str(step) / MANIFEST
    if not path.is_file():
        raise CheckpointError(f"it has no {MANIFEST} (written by an older navjax, or torn)")
    try:
        meta = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"its {MANIFEST} cannot be read ({storage.describe(err)})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("format"), int):
        raise CheckpointError(f"its {MANIFEST} has no format number")
    return meta


def _first_difference(want: dict, have: dict, prefix: str = "") -> str | None:
    for key in list(want) + [k for k in have if k not in want]:
        a, b = want.get(key, "<absent>"), have.get(key, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            found = _first_difference(a, b, f"{prefix}{key}.")
            if found:
                return found
        elif a != b:
            return f"{prefix}{key}={b!r} there, {a!r} here"
    return None


def check_identity(step: int, meta: dict, identity: dict | None, where: str) -> None:
    """Raise CheckpointMismatch unless checkpoint ``step`` is of this format and (given
    an ``identity``) of this run."""
    if meta["format"] > FORMAT:
        raise CheckpointMismatch(
            f"checkpoint {step} in {where} has format {meta['format']}, newer than this "
            f"navjax reads ({FORMAT}); use the navjax that wrote it"
        )
    diff = None if identity is None else _first_difference(identity, meta.get("identity", {}))
    if diff:
        raise CheckpointMismatch(f"checkpoint {step} in {where} is of another run: {diff}")


def restore(
    run_dir: str | Path,
    template: Any,
    identity: dict | None = None,
    on_skip: Callable[[str], None] | None = None,
    at_most: int | None = None,
) -> Restored:
    """Restore the newest usable checkpoint of ``run_dir`` (of chunk ``at_most`` or
    before, where given) into ``template``'s structure.

    ``template`` may be abstract (``jax.eval_shape`` of the initial state). With
    ``identity``, a checkpoint whose manifest records another identity is refused.
    Checkpoints that are torn or corrupt are skipped, newest first, each with one line
    passed to ``on_skip``. Raises CheckpointMismatch for a checkpoint of another run,
    layout or newer format, and CheckpointError when there is none or none is usable.
    """
    root = checkpoint_dir(run_dir)
    want = signature(template)
    abstract = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), template)

    def fit(step: int, meta: dict) -> Any:
        check_identity(step, meta, identity, repr(str(root)))
        if meta.get("signature") != want:
            diff = _first_difference(want, meta.get("signature") or {})
            raise CheckpointMismatch(
                f"checkpoint {step} in {str(root)!r} holds a training state of another "
                f"layout: {diff}"
            )
        return abstract

    return _newest_usable(run_dir, fit, _read, on_skip, at_most)


def restore_part(
    run_dir: str | Path,
    part: dict[str, Any],
    on_skip: Callable[[str], None] | None = None,
) -> Restored:
    """Restore only some fields of the newest usable checkpoint's training state.

    ``part`` maps a field of the state (``"agent"``, ``"episode"``) to an abstract tree
    of it; its leaves must match the checkpoint's in everything but their leading axis
    (the seeds trained together), which is taken from the checkpoint. The files are
    verified as by `restore`; ``Restored.state`` is a dict of the fields. Raises
    CheckpointMismatch when a field does not fit, CheckpointError when there is no
    usable checkpoint.
    """
    import orbax.checkpoint as ocp

    root = checkpoint_dir(run_dir)

    def fit(step: int, meta: dict) -> dict:
        check_identity(step, meta, None, repr(str(root)))
        stored = meta.get("signature") or {}
        for name, tree in part.items():
            for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
                where = f".{name}{jax.tree_util.keystr(path)}"
                have = stored.get(where)
                want = [list(leaf.shape)[1:], str(np.dtype(leaf.dtype))]
                if have is None or [have[0][1:], have[1]] != want:
                    raise CheckpointMismatch(
                        f"checkpoint {step} in {str(root)!r} does not fit: {where} is "
                        f"{have!r} there, [[seeds, *{want[0]}], {want[1]!r}] here"
                    )
        return {name: _as_stored(name, tree, stored) for name, tree in part.items()}

    def read(folder: Path, item: dict) -> dict:
        args = ocp.args.PyTreeRestore(
            item=item,
            restore_args=ocp.checkpoint_utils.construct_restore_args(item),
            partial_restore=True,
        )
        return storage.checkpointer(pytree=True).restore(folder, args=args)

    return _newest_usable(run_dir, fit, read, on_skip)


def _newest_usable(run_dir, fit, read, on_skip, at_most: int | None = None) -> Restored:
    """The newest checkpoint whose manifest ``fit(step, meta)`` accepts (returning what
    ``read(state_folder, it)`` restores, or raising CheckpointMismatch) and whose files
    match the manifest; torn or corrupt ones are skipped, each with a line to
    ``on_skip``."""
    root = checkpoint_dir(run_dir)
    found = [k for k in steps(run_dir) if at_most is None or k <= at_most]
    if not found:
        raise CheckpointError(f"no checkpoints in {str(root)!r}")
    skipped: list[str] = []
    problems: list[str] = []
    for step in reversed(found):
        folder = root / str(step)
        try:
            meta = read_manifest(run_dir, step)
        except CheckpointError as err:
            problem = str(err)
        else:
            item = fit(step, meta)
            problem = _verify_files(folder / STATE, meta.get("files") or {})
            if problem is None:
                try:
                    with storage.contained():
                        state = read(folder / STATE, item)
                except Exception as err:  # orbax and tensorstore raise many kinds
                    problem = f"it cannot be read ({storage.describe(err)})"
                else:
                    # Device arrays, as the initial state: numpy arrays would make the
                    # compiled chunk compile again for their other placement.
                    return Restored(step, jax.device_put(state), meta, skipped)
        problems.append(f"{step} ({problem})")
        reason = f"skipped checkpoint {step} in {str(root)!r}: {problem}"
        skipped.append(reason)
        if on_skip is not None:
            on_skip(reason)
    raise CheckpointError(f"no usable checkpoint in {str(root)!r}: " + "; ".join(problems))


def _as_stored(name: str, tree: Any, stored: dict[str, list]) -> Any:
    """``tree`` (field ``name`` of a state) with the shapes of the ``stored`` signature."""

    def leaf(path, x):
        shape = stored[f".{name}{jax.tree_util.keystr(path)}"][0]
        return jax.ShapeDtypeStruct(tuple(shape), x.dtype)

    return jax.tree_util.tree_map_with_path(leaf, tree)
