"""One writer per run directory: an exclusive ``fcntl.flock`` on ``DIR/.lock``, taken before anything else
of a run is read or built. A second run into the same directory fails at once, naming the process that
holds the lock. The kernel releases the lock when its holder ends, however it ends (``SIGKILL`` included),
so a stale lock file never blocks a later run.
"""

from __future__ import annotations

import os
from pathlib import Path

from ldbench.bench import ResultsError

LOCK_FILE = ".lock"

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no locking
    fcntl = None


class RunLock:
    """``with RunLock(directory):`` holds the directory's lock for the block (``ResultsError`` if another
    process holds it, or the lock file cannot be created)."""

    def __init__(self, directory) -> None:
        self.path = Path(directory) / LOCK_FILE
        self.fd: int | None = None

    def acquire(self) -> None:
        if fcntl is None:
            return
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ResultsError(f"results directory {str(self.path.parent)!r}: cannot create its lock file "
                               f"{LOCK_FILE} ({exc.strerror or exc}); the directory must be writable") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_pid(fd)
            os.close(fd)
            who = f"pid {holder}" if holder else "another process"
            raise ResultsError(f"results directory {str(self.path.parent)!r} is in use by another ldbench run "
                               f"({who}); wait for it to end or use another --out") from None
        except OSError as exc:
            os.close(fd)
            raise ResultsError(f"results directory {str(self.path.parent)!r}: cannot lock {LOCK_FILE} "
                               f"({exc.strerror or exc})") from None
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError:  # the lock is held; the pid in the file is only for the message of a second run
            pass
        self.fd = fd

    def release(self) -> None:
        if self.fd is not None:
            try:
                fcntl.flock(self.fd, fcntl.LOCK_UN)
            finally:
                os.close(self.fd)
                self.fd = None

    def __enter__(self) -> "RunLock":
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode().strip()
        return int(text) if text.isdigit() else None
    except (OSError, ValueError):
        return None
