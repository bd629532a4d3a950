"""Where a run's records go: `Sink` and the three the runner uses by default, the
metrics file, TensorBoard and a progress bar. Each receives one record per seed after
every chunk."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import sys
import time
from pathlib import Path

from navjax import config as config_lib
from navjax.training.run_dir import seed_dir, write_text


@dataclasses.dataclass
class RunInfo:
    """The run as sinks see it. ``records[i]`` are seed i's chunk records so far (those
    of the checkpoint a resume continues from, then one more per chunk)."""

    run_dir: Path
    cfg: config_lib.Config
    seeds: list[int]
    num_chunks: int
    steps_per_chunk: int
    start_chunk: int
    records: list[list[dict]]

    def seed_dir(self, i: int) -> Path:
        """Where seed i's metrics, policy and summary go."""
        return seed_dir(self.run_dir, self.seeds, i)


class Sink:
    """Receives a run's records. Override what you need; the runner calls ``open`` once
    before the first chunk of this process, ``chunk`` after every chunk with one record
    per seed, and ``close`` at the end, also after a failure. An OSError from a sink
    stops the run as a write failure."""

    def open(self, run: RunInfo) -> None:
        pass

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        pass

    def close(self, run: RunInfo) -> None:
        pass


class JsonlSink(Sink):
    """``metrics.jsonl``: one JSON record per chunk and seed. On a resume the file is
    first rewritten (atomically) to hold exactly the records of the checkpoint."""

    def __init__(self):
        self._files: list = []

    def open(self, run: RunInfo) -> None:
        for i, recs in enumerate(run.records):
            path = run.seed_dir(i) / "metrics.jsonl"
            write_text(path, "".join(json.dumps(r) + "\n" for r in recs))
            self._files.append(path.open("a"))

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        for f, r in zip(self._files, records, strict=True):
            f.write(json.dumps(r) + "\n")
            f.flush()

    def close(self, run: RunInfo) -> None:
        for f in self._files:
            try:
                f.close()
            except OSError:
                pass
        self._files = []


class TensorBoardSink(Sink):
    """TensorBoard scalars in ``tb/``, against env steps, written synchronously (no
    writer thread, so a full disk is an error here, not a traceback in a thread). A
    resume writes a fresh event file with the checkpoint's records and removes the old
    ones, so that nothing past the checkpoint is shown twice."""

    def __init__(self):
        self._writers: list = []

    @staticmethod
    def _write(writer, record: dict) -> None:
        tb = _tensorboardx()

        for name, value in record.items():
            if isinstance(value, (int, float)) and name != "chunk":
                writer.write_event(
                    tb.Event(
                        wall_time=time.time(),
                        step=int(record["env_steps"]),
                        summary=tb.scalar(name, float(value)),
                    )
                )

    def open(self, run: RunInfo) -> None:
        EventsWriter = _tensorboardx().EventsWriter

        for i, recs in enumerate(run.records):
            folder = run.seed_dir(i) / "tb"
            old = list(folder.glob("events.out.tfevents.*")) if folder.is_dir() else []
            folder.mkdir(parents=True, exist_ok=True)
            writer = EventsWriter(str(folder / "events"), f".{os.getpid()}")
            for r in recs:
                self._write(writer, r)
            writer.flush()
            for path in old:
                path.unlink(missing_ok=True)
            self._writers.append(writer)

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        for w, r in zip(self._writers, records, strict=True):
            self._write(w, r)
            w.flush()

    def close(self, run: RunInfo) -> None:
        for w in self._writers:
            try:
                w.close()
            except OSError:
                pass
        self._writers = []


@functools.cache
def _tensorboardx():
    """The parts of tensorboardX the TensorBoard sink uses. tensorboardX imports PyTorch
    where it is installed, for functions this sink never calls (2-5 s on a 2-core CPU):
    the import is kept from it unless PyTorch is loaded already."""
    import types

    blocked = "torch" not in sys.modules
    if blocked:
        sys.modules["torch"] = None  # "import torch" raises ImportError meanwhile
    try:
        from tensorboardX.event_file_writer import EventsWriter
        from tensorboardX.proto.event_pb2 import Event
        from tensorboardX.summary import scalar
    finally:
        if blocked:
            del sys.modules["torch"]
    return types.SimpleNamespace(EventsWriter=EventsWriter, Event=Event, scalar=scalar)


class ProgressBar(Sink):
    """A tqdm bar over env steps with the episodes and the recent success of each seed."""

    def __init__(self, desc: str | None = None):
        self.desc = desc
        self._bar = None
        self._heldout = None  # the latest held-out Rs of each seed, as shown

    def open(self, run: RunInfo) -> None:
        from tqdm import tqdm

        self._bar = tqdm(
            total=run.num_chunks * run.steps_per_chunk,
            initial=run.start_chunk * run.steps_per_chunk,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
            desc=self.desc,
        )

    def chunk(self, run: RunInfo, records: list[dict]) -> None:
        rates = [r["recent_success_rate"] for r in records]
        first = records[0]
        if any("heldout_Rs" in r for r in records):
            self._heldout = " ".join(f"{r['heldout_Rs']:.0f}%" for r in records)
        extra = {"heldout": self._heldout} if self._heldout else {}
        self._bar.update(run.steps_per_chunk)
        self._bar.set_postfix(
            episodes=first["episodes"],
            success=" ".join("-" if x is None else f"{100 * x:.0f}%" for x in rates),
            ret=f"{first['episode_return']:.0f}" if first["episode_return"] is not None else "-",
            sps=f"{first['env_steps_per_s']:.0f}",
            **extra,
        )

    def close(self, run: RunInfo) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def default_sinks(progress: bool = True) -> list[Sink]:
    """Metrics JSONL and TensorBoard, and the progress bar unless ``progress`` is off."""
    sinks: list[Sink] = [JsonlSink(), TensorBoardSink()]
    if progress:
        sinks.append(ProgressBar())
    return sinks
