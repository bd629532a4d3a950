"""The run loop: train a config in a run folder, chunk by chunk, and everything a
user relies on around it.

`train` is the one loop of the project (the command, the benchmarks and the tests all
go through it). It locks the run folder, compiles the init and the chunk in threads
while it restores a checkpoint or opens the sinks, trains chunk by chunk (a record per
chunk and seed to every sink, held-out evaluations, checkpoints), stops by the config's
rules, then exports each seed's policy, evaluates it and writes its summary. Failures
are `RunError`s of one line (`navjax.training.errors`); Ctrl-C checkpoints and says how
to continue.
"""

from __future__ import annotations

import dataclasses
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

from navjax import ahead as ahead_lib
from navjax import config as config_lib
from navjax import storage
from navjax.spec import Spec, resolve
from navjax.training import checkpoint, compiled, evaluations, processes, records
from navjax.training import run_dir as run_dir_lib
from navjax.training.errors import BadInput, Diverged, Interrupted, RunError, WriteFailed, last_good
from navjax.training.learner import learner_from, read_init_from
from navjax.training.sinks import RunInfo, Sink, default_sinks

KEEP_CHECKPOINTS = 2


@dataclasses.dataclass
class RunResult:
    run_dir: Path
    seeds: list[int]
    state: Any  # the final training state, vmapped over seeds
    records: list[list[dict]]
    summaries: list[dict]


def _say(msg: str) -> None:
    print(msg, flush=True)


def _warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr, flush=True)


def train(
    cfg: config_lib.Config,
    *,
    seeds: Sequence[int] | None = None,
    run_dir: str | Path | None = None,
    resume: bool = False,
    sinks: Sequence[Sink] | None = None,
    progress: bool = True,
    say: Callable[[str], None] = _say,
    warn: Callable[[str], None] = _warn,
    init_from: str | Path | None = None,
) -> RunResult:
    """Train ``cfg`` in a run folder, or continue the one at ``run_dir`` (``resume``).

    seeds: the seeds trained together in one program (default: the config's seed; on
      a resume, those the folder records).
    run_dir: the folder; by default a new ``<cfg.run_dir>/<cfg.name>`` (``-1``, ``-2``,
      ... if taken). A new run needs a folder that does not exist or is empty.
    sinks: what receives the records (default `default_sinks`).
    say, warn: one-line messages (stdout and stderr by default).
    init_from: a run folder whose learner (and reward-schedule episode counter) the run
      starts from instead of a fresh one (`learner_from`); a resume before the first
      checkpoint starts from it again.

    Raises `RunError` (one line; see its subclasses) and returns a `RunResult`.
    """
    try:  # resolved once, here; the devices a run spreads over are known only now
        spec = resolve(cfg)
    except config_lib.ConfigError as err:
        raise BadInput(str(err)) from None
    if seeds is not None:
        seeds = [int(s) for s in seeds]
        if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
            raise ValueError(f"seeds={seeds} must be distinct non-negative integers")
    # Before the run folder is made: bad program settings or a bad source leave nothing.
    init, start = compiled.programs(spec).init, None
    if init_from is not None and not resume:
        n = 1 if seeds is None else len(seeds)
        abstract = init.eval_shape(jnp.asarray(seeds or [cfg.seed]))
        start = learner_from(init_from, abstract, n, say, warn)
    if processes.several():
        run_dir, lock = processes.open_run_dir(cfg, run_dir, resume)
    else:
        run_dir = run_dir_lib.prepare(cfg, run_dir, resume)
        lock = run_dir_lib.RunLock(run_dir).acquire()
    try:
        if lock.took_over and lock.took_over.get("pid") not in (None, os.getpid()):
            where = str(lock.path.parent)
            warn(
                f"took over the lock of process {lock.took_over['pid']} on {where!r}, "
                "which is no longer running"
            )
        return _run(spec, run_dir, seeds, resume, sinks, progress, say, warn, init_from, start)
    except KeyboardInterrupt:  # outside the chunk loop: starting, exporting, evaluating
        latest = checkpoint.latest_step(run_dir)
        where = "no checkpoint was written yet" if latest is None else last_good(run_dir, latest)
        raise Interrupted(f"interrupted; {where}") from None
    finally:
        lock.release()


def _run(
    spec: Spec, run_dir: Path, seeds, resume, sinks, progress, say, warn, init_from, start
) -> RunResult:
    cfg = spec.cfg
    if resume:
        seeds = run_dir_lib.read_seeds(run_dir, cfg)
        init_from = read_init_from(run_dir)
    else:
        seeds = [cfg.seed] if seeds is None else seeds
        if processes.lead():
            run_dir_lib.write_run_files(run_dir, cfg, seeds, init_from)
    if not processes.lead():  # process 0 speaks and writes for all
        say, sinks = (lambda msg: None), []
    loop = _Loop(spec, run_dir, seeds, say)
    loop.start(resume, warn, init_from, start)
    if loop.finished() and processes.agree(loop.summaries_written()):
        say(f"run {str(run_dir)!r} is complete (chunk {loop.done} of {loop.total}); nothing to do")
        summaries = run_dir_lib.read_summaries(run_dir, seeds)
        return RunResult(run_dir, seeds, loop.rs, loop.records, summaries)
    loop.train(list(default_sinks(progress) if sinks is None else sinks))
    if not processes.lead():
        return RunResult(run_dir, seeds, loop.rs, loop.records, [])
    summaries = evaluations.finish(
        spec, loop.trainer, run_dir, seeds, loop.rs, loop.records, loop.elapsed, say, loop.confirmed
    )
    why = {
        "steps": f"all {cfg.train.total_env_steps:,} env steps",
        "max_episodes": f"{cfg.train.max_episodes:,} episodes",
        "target_success": f"held-out Rs reached {cfg.train.target_success:g}%, confirmed",
        "time_budget": f"the time budget of {cfg.train.time_budget_s:g} s",
    }.get(summaries[0]["stopped_by"], summaries[0]["stopped_by"])
    say(f"done in {summaries[0]['total_seconds']:.0f} s ({why}); wrote {run_dir}")
    return RunResult(run_dir, seeds, loop.rs, loop.records, summaries)


class _Loop:
    """One process's share of a run: its programs, the training state, the records so
    far, the newest checkpoint and the evaluations that confirmed the target."""

    def __init__(self, spec: Spec, run_dir: Path, seeds: list[int], say):
        self.spec, self.run_dir, self.seeds, self.say = spec, run_dir, seeds, say
        self.cfg = cfg = spec.cfg
        self.trainer, self.init, self.chunk, self.pool = compiled.programs(spec)
        self.total = compiled.num_chunks(cfg)
        self.iters, self.n_envs = cfg.train.iters_per_chunk, cfg.env.num_envs
        self.per_chunk = self.n_envs * self.iters
        self.identity = {"config": spec.identity, "seeds": seeds}
        # Where this process's checkpoints go; with several, each keeps its own share.
        self.own = processes.own_dir(run_dir)
        if processes.several():
            self.identity["processes"] = [processes.index(), processes.count()]
        self.t_start = time.perf_counter()
        self.prior = 0.0  # seconds trained before this process (a resume)
        self.done = 0
        self.records: list[list[dict]] = [[] for _ in seeds]
        self.rs = None
        self.saved_at: int | None = None
        # Each seed's latest confirming evaluation (chunk, result): the final evaluation
        # when the run stops at that chunk (the same policy on the same episodes).
        self.confirmed: dict[int, tuple[int, dict]] = {}
        self.ahead: list = []
        self.actor0 = None
        self.pool_warned = False  # a pool that ran short is said once (start sets warn)

    def elapsed(self) -> float:
        return self.prior + time.perf_counter() - self.t_start

    def finished(self) -> bool:
        """Whether a stop rule holds (process 0's answer, with several processes)."""
        done = records.stop_reason(self.cfg, self.records, self.done, self.total) is not None
        return processes.agree(done) if processes.several() else done

    def summaries_written(self) -> bool:
        return all(
            (run_dir_lib.seed_dir(self.run_dir, self.seeds, i) / "summary.json").is_file()
            for i in range(len(self.seeds))
        )

    def start(self, resume: bool, warn, init_from, start) -> None:
        """Announce the run, start compiling, and restore the newest checkpoint or make
        the first state (from ``start``'s learner where given)."""
        cfg, seeds, run_dir, self.warn = self.cfg, self.seeds, self.run_dir, warn
        s_label = f"{len(seeds)} seeds" if len(seeds) > 1 else f"seed {seeds[0]}"
        self.say(
            f"run: {run_dir}  ({cfg.agent.algo}, {cfg.env.state_space} state, "
            f"{cfg.env.reward_schedule} reward, {self.n_envs} envs, {s_label}, "
            f"{self.total} chunks of {self.iters} iterations)"
        )
        seeds_array = jnp.asarray(seeds)
        home = compiled.home(self.trainer)
        shapes = self.init.eval_shape(seeds_array)
        found = checkpoint.steps(self.own) if resume else []
        newest = processes.common_step(found) if processes.several() else max(found, default=None)
        stored = newest is not None
        # Compilation starts here, in threads (navjax.ahead): the init of a fresh run and
        # the chunk side by side, while this thread restores a checkpoint.
        first_state = None if stored else compiled.compiled_ahead(self.init, seeds_array)
        goes_on = not stored or records.goes_on(cfg, self.own, self.total)
        abstract = ahead_lib.abstract(shapes, home)
        # Read off the state's shapes: a trace of the pool here would hold the chunk back.
        pool = ahead_lib.abstract(self.trainer.pool_shapes(shapes), home)
        self.run_chunk, self.run_pool = self.chunk, self.pool
        if goes_on:
            self.run_chunk = compiled.compiled_ahead(self.chunk, abstract, pool)
            # Queued behind the init and the chunk: it compiles once the init has.
            self.run_pool = compiled.compiled_ahead(self.pool, abstract.key)
        if stored:
            self._restore(shapes, home, warn, newest)
        elif resume:
            self.say(f"no checkpoint in {str(run_dir)!r} yet: starting from the beginning")
        if self.rs is None:
            rs = first_state(seeds_array)
            if init_from is not None and start is None:  # a resume before its checkpoint
                start = learner_from(init_from, rs, len(seeds), self.say, warn)
            self.rs = rs if start is None else rs.replace(**start)
        # One placement for a fresh and a restored state (orbax restores committed
        # arrays, a jitted init returns uncommitted ones): else the chunk compiles twice.
        self.rs = jax.device_put(self.rs, home)
        # The evaluation program compiles in a thread once the first chunk runs (started
        # earlier, it would slow the chunk's compilation as much as it saves later); it
        # needs an actor of the right shapes, taken now, before the chunk takes the state.
        if not self.finished():
            self.actor0 = evaluations.seed_actors(self.trainer, self.rs)[0]
        self.saved_at = self.done if resume and self.done else None

    def _restore(self, shapes, home, warn, newest: int) -> None:
        several = processes.several()
        template = processes.local_template(shapes, home) if several else shapes
        try:
            restored = checkpoint.restore(
                self.own, template, self.identity, on_skip=warn, at_most=newest
            )
        except checkpoint.CheckpointError as err:
            raise BadInput(str(err)) from None
        if several and processes.gather(restored.step).min() != restored.step:
            raise BadInput(
                f"the processes hold no complete checkpoint in common (this one: chunk "
                f"{restored.step}); start the run again"
            )
        state = restored.state
        self.rs = processes.from_local_share(state, shapes, home) if several else state
        self.done = restored.step
        self.records = [list(r) for r in restored.meta["records"]]
        self.prior = float(restored.meta["elapsed_s"])
        self.say(f"resuming after chunk {self.done} of {self.total}")

    def save(self, k: int) -> None:
        """Checkpoint after chunk ``k`` (once)."""
        if k == self.saved_at:
            return
        meta = {
            "identity": self.identity,
            "records": self.records,
            "elapsed_s": self.records[0][-1]["time_s"] if self.records[0] else self.elapsed(),
            "navjax": run_dir_lib.version(),
        }
        state = processes.local_share(self.rs) if processes.several() else self.rs
        try:
            checkpoint.save(self.own, k, state, meta, keep=KEEP_CHECKPOINTS)
        except checkpoint.CheckpointWriteError as err:
            raise WriteFailed(f"{err}; {last_good(self.run_dir, self.saved_at)}") from None
        self.saved_at = k

    def train(self, sinks: list[Sink]) -> None:
        """Chunks until a stop rule holds, then a checkpoint; every sink opened and
        closed, also on a failure."""
        run_dir = self.run_dir
        info = RunInfo(
            run_dir, self.cfg, self.seeds, self.total, self.per_chunk, self.done, self.records
        )
        recents = [records.recent_from(r) for r in self.records]
        opened: list[Sink] = []
        try:
            for sink in sinks:
                sink.open(info)
                opened.append(sink)
            while not self.finished():
                new = self._chunk(recents)
                for sink in sinks:
                    sink.chunk(info, new)
                every = self.cfg.train.checkpoint_every
                if every and self.done % every == 0:
                    self.save(self.done)
            self.save(self.done)
        except KeyboardInterrupt:
            for sink in opened:
                sink.close(info)
            opened = []
            raise self._interrupted() from None
        except (jax.errors.JaxRuntimeError, ValueError) as err:
            if not (processes.several() and processes.peer_lost(err)):
                raise
            raise processes.lost(err, self.done + 1, run_dir, self.saved_at) from None
        except OSError as err:
            name = getattr(err, "filename", None) or str(run_dir)
            raise WriteFailed(
                f"cannot write {str(name)!r}: {storage.describe(err)}; "
                f"{last_good(run_dir, self.saved_at)}"
            ) from None
        finally:
            for sink in opened:
                sink.close(info)
            # Also when the run fails: a process that exits while the thread is inside
            # XLA's compiler aborts ("terminate called ..." and SIGABRT) instead of
            # reporting its error and exit status.
            ahead_lib.wait(self.ahead)

    def _interrupted(self) -> Interrupted:
        try:
            self.save(self.done)
            where = f"checkpoint at chunk {self.done}"
        except (RuntimeError, RunError):  # interrupted inside a dispatch: its input is gone
            where = last_good(self.run_dir, self.saved_at)
        return Interrupted(
            f"interrupted; {where}; continue with: python -m navjax.train --resume {self.run_dir}"
        )

    def _chunk(self, recents) -> list[dict]:
        """Train one chunk; its record for each seed (with held-out evaluations where
        due). Diverged where it reports a NaN or an infinity."""
        t0 = time.perf_counter()
        self.rs, raw = self.run_chunk(self.rs, self.run_pool(self.rs.key))
        if self.actor0 is not None:
            self.ahead = evaluations.compile_ahead(self.spec, self.trainer, self.actor0)
            self.actor0 = None
        raw = processes.on_host(raw)
        dt = time.perf_counter() - t0
        k = self.done + 1
        self._check_finite(raw.pop("first_nonfinite"), raw, k)
        new = []
        for i in range(len(self.seeds)):
            m = records.summarise_chunk(
                {n: v[i] for n, v in raw.items()}, k, self.elapsed(), recents[i]
            )
            m["env_steps_per_s"] = self.per_chunk / dt
            m["updates_per_s"] = m["updates"] / dt
            self.records[i].append(m)
            new.append(m)
        if not self.pool_warned and (short := records.pool_overrun(new, self.trainer)):
            self.pool_warned = True
            self.warn(short)
        every = self.cfg.train.heldout_every
        if every and (k % every == 0 or k == self.total):
            self._evaluate(k, new)
        self.done = k
        return new

    def _check_finite(self, health: dict, raw: dict, k: int) -> None:
        for i, seed in enumerate(self.seeds):
            bad = records.first_nonfinite(
                {n: v[i] for n, v in health.items()},
                self.iters,
                self.n_envs,
                int(raw["env_steps"][i]),
            )
            if bad is not None:
                who = f"seed {seed}: " if len(self.seeds) > 1 else ""
                raise Diverged(
                    f"{who}non-finite {bad[0]} in chunk {k} (by env step {bad[1]:,}); "
                    f"stopped without exporting a policy; {last_good(self.run_dir, self.saved_at)}"
                )

    def _evaluate(self, k: int, new: list[dict]) -> None:
        """The held-out evaluation after chunk ``k``, and where every seed reached the
        target, the confirmation on fresh episodes."""
        cfg = self.cfg
        for m, result in zip(
            new, evaluations.heldout(self.spec, self.trainer, self.rs), strict=True
        ):
            m.update(result, heldout_at_s=self.elapsed())
        target = cfg.train.target_success
        if not (target and cfg.train.eval_episodes and k < self.total):
            return
        if all(m["heldout_Rs"] >= target for m in new):
            confirmations = evaluations.heldout(self.spec, self.trainer, self.rs, True)
            for i, (m, result) in enumerate(zip(new, confirmations, strict=True)):
                full = result.pop("_result", None)
                if full is not None:
                    self.confirmed[i] = (k, full)
                m.update(result, confirm_at_s=self.elapsed())
