"""The ``serial`` executor's record of the call in flight, so that a run whose process a method ended
(``os._exit``, a segfault) can be resumed past that instance instead of dying on it again.

Two files in the run's ``chunks/`` directory: ``.inflight.json`` describes the piece of work in progress
(written once per piece) and ``.inflight`` holds the heartbeat of ``guard`` (position, deadline, phase, end
of the run), memory-mapped so that writing it before every call costs a store, not a system call. The
kernel keeps a mapped file's pages when the process dies, so ``recover`` reads what was running.

A process can also die of a kill from outside (the user's ``kill -9``) in the middle of an innocent call.
So the first time a call is found in flight it is only remembered (``.inflight-suspects.json``) and run
again; only when the process dies in the same call a second time is it the method's doing, and its rows are
recorded as ``error``. An interrupted run therefore still resumes to exactly the uninterrupted result.
"""

from __future__ import annotations

import json
import mmap
import os
from pathlib import Path

import numpy as np

from . import guard

BEAT_FILE = ".inflight"
TASK_FILE = ".inflight.json"
SUSPECTS_FILE = ".inflight-suspects.json"
FILES = (BEAT_FILE, TASK_FILE, SUSPECTS_FILE)


class InFlight:
    """The record of one run directory's ``chunks/`` (see the module docstring)."""

    def __init__(self, chunks: Path) -> None:
        self.task_path = Path(chunks) / TASK_FILE
        self.beat_path = path = Path(chunks) / BEAT_FILE
        size = 8 * guard.BEAT_SLOTS
        with open(path, "w+b") as fh:
            fh.write(b"\0" * size)
            fh.flush()
            self._map = mmap.mmap(fh.fileno(), size)
        self.beat = np.frombuffer(self._map, dtype=np.float64, count=guard.BEAT_SLOTS)

    def begin(self, task):
        """Record ``task`` as in progress; returns the heartbeat its calls write."""
        record = {"pid": os.getpid(), "kind": task.kind, "set": task.set, "spec": task.spec, "index": task.index,
                  "key": task.key, "hash": task.hash, "instances": [int(i) for i in task.instances],
                  "rounds": task.timing.rounds if task.timing is not None else 0}
        tmp = self.task_path.with_name(self.task_path.name + ".tmp")
        self.beat[:] = 0.0
        try:
            tmp.write_text(json.dumps(record))
            os.replace(tmp, self.task_path)
        except OSError:  # a full disk: the record is best effort (the next chunk's write reports the disk)
            for path in (tmp, self.task_path):
                try:
                    path.unlink(missing_ok=True)
                except OSError:
                    pass
        return self.beat

    def end(self) -> None:
        self.beat[:] = 0.0
        try:
            self.task_path.unlink(missing_ok=True)
        except OSError:
            pass

    def close(self) -> None:
        """The run ended (normally, or by an exception of the harness's own): no call is in flight, and
        neither file is needed."""
        self.end()
        self.beat = None
        try:
            self._map.close()
        except BufferError:  # a traceback being handled still refers to the heartbeat; the map goes with it
            pass
        try:
            self.beat_path.unlink(missing_ok=True)
        except OSError:
            pass


def recover(chunks: Path) -> dict | None:
    """What an earlier run's process was doing when it died: the task record with ``phase``, the
    ``instances`` (indices in the set) that the call concerned and ``repeated`` (True when the process died
    in this same call before: then it is the method's doing); None if no call was running. The record files
    are removed; the suspects are kept."""
    chunks = Path(chunks)
    task_path, beat_path = chunks / TASK_FILE, chunks / BEAT_FILE
    try:
        record = json.loads(task_path.read_text())
        beat = np.frombuffer(beat_path.read_bytes()[:8 * guard.BEAT_SLOTS], dtype=np.float64)
    except (OSError, ValueError):
        record, beat = None, None
    for path in (task_path, beat_path):
        path.unlink(missing_ok=True)
    if record is None or beat is None or len(beat) < guard.BEAT_SLOTS or beat[1] <= 0:
        return None
    code = int(beat[2])
    record["phase"] = guard.PHASES[code] if 0 <= code < len(guard.PHASES) else "a call"
    position, run_end = int(beat[0]), int(beat[3])
    instances = record.get("instances", [])
    if record["kind"] == "solve" and 0 <= position < len(instances):
        stop = position + 1 if record["phase"] == "solve" else max(run_end, position + 1)
        record["instances"] = instances[position:stop]
    else:
        record["instances"] = []
    suspects_path = chunks / SUSPECTS_FILE
    try:
        suspects = json.loads(suspects_path.read_text())
    except (OSError, ValueError):
        suspects = []
    this = [record["kind"], record["set"], record["key"], record["hash"], record["phase"], record["instances"]]
    record["repeated"] = this in suspects
    if not record["repeated"]:
        suspects.append(this)
        tmp = suspects_path.with_name(suspects_path.name + ".tmp")
        tmp.write_text(json.dumps(suspects))
        os.replace(tmp, suspects_path)
    return record
