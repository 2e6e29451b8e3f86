"""The rules every call of a method runs under, wherever it runs (DESIGN section 11).

- **Time limits** for ``prepare``, ``reset``, ``solve`` and ``solve_batch``: ``SIGALRM`` interrupts Python
  code at the limit where the call runs in a process's main thread, a call that returns late is classified
  when it returns, and a **heartbeat** (shared memory: position, deadline, phase, end of the run, limit)
  lets the ``process`` executor's watchdog stop a worker stuck in C code, which no signal interrupts.
- **Exceptions**: anything a method raises, ``KeyboardInterrupt`` and ``SystemExit`` included, is that
  call's ``error`` (with the traceback); only a real Ctrl-C of the user (``SIGINT`` in the main process,
  seen by ``watch_user_interrupt``) stops the run.
- **Worker processes** die with their parent (``PR_SET_PDEATHSIG`` on Linux, and a thread that watches
  ``os.getppid()`` everywhere), so no kill of the main process, ``SIGKILL`` included, leaves orphans; and a
  worker's address space can be capped per piece of work (``RLIMIT_AS``), so that a method that exhausts
  memory gets ``error`` rows (``MemoryError``) instead of taking the machine down.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

PHASES = ("idle", "prepare", "reset", "solve", "solve_batch", "invariance")
PHASE_CODE = {name: float(i) for i, name in enumerate(PHASES)}
BEAT_SLOTS = 5  # position, kill-at (time.monotonic; 0 = idle), phase code, end of the run, time limit


@dataclass(frozen=True)
class Limits:
    """The limits a piece of work runs under (from the run configuration)."""

    solve_s: float = 10.0          # solve and reset, per call
    prepare_s: float = 120.0       # prepare, per call
    consecutive: int = 3           # timeouts (or worker deaths) in a row before the rest is skipped
    memory_mb: float = 0.0         # address space a worker may add per piece of work; 0: no cap

    def for_phase(self, phase: str, size: int = 1) -> float:
        if phase == "prepare":
            return self.prepare_s
        if phase == "solve_batch":
            return self.solve_s * max(1, size)
        return self.solve_s


def grace(limit: float) -> float:
    """How long past its limit a call may run before the watchdog stops its worker."""
    return max(1.0, limit)


class CallTimeout(BaseException):
    """Raised by SIGALRM inside a call (a BaseException, so that a method's ``except Exception`` lets it pass)."""


def _on_alarm(signum, frame):  # pragma: no cover - timing dependent
    raise CallTimeout()


# --- the user's Ctrl-C ----------------------------------------------------------------------------------

_user_interrupt = False


def _on_sigint(signum, frame):
    global _user_interrupt
    _user_interrupt = True
    raise KeyboardInterrupt


def user_interrupted() -> bool:
    """Whether the user pressed Ctrl-C (as opposed to a method raising ``KeyboardInterrupt``)."""
    return _user_interrupt


@contextlib.contextmanager
def watch_user_interrupt():
    """Within the block, a SIGINT of the main process is recorded before it raises ``KeyboardInterrupt``,
    so that ``call`` can tell the user's Ctrl-C from a method's ``raise KeyboardInterrupt``."""
    global _user_interrupt
    _user_interrupt = False
    main = threading.current_thread() is threading.main_thread()
    if not main or signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        yield
        return
    previous = signal.signal(signal.SIGINT, _on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


# --- calls ----------------------------------------------------------------------------------------------

class Guard:
    """Runs method calls under the time limits (module docstring). Use it as a context manager: it installs
    the SIGALRM handler where it can (the main thread) and restores the previous one."""

    def __init__(self, heartbeat=None) -> None:
        self.beat = heartbeat
        self.alarm = threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer")
        self._previous = None
        self.out_of_memory = False  # a call raised MemoryError: its process should start afresh
        self.method_seconds = 0.0   # time spent inside the method's calls (the rest is the harness's)

    def __enter__(self) -> "Guard":
        if self.alarm:
            self._previous = signal.signal(signal.SIGALRM, _on_alarm)
        return self

    def __exit__(self, *exc) -> None:
        if self.alarm:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
            signal.signal(signal.SIGALRM, self._previous)

    def arm(self, phase: str, limit: float, position: int = -1, run_end: int = -1) -> None:
        beat = self.beat
        if beat is not None:
            beat[0] = position
            beat[2] = PHASE_CODE[phase]
            beat[3] = run_end
            beat[4] = limit
            beat[1] = time.monotonic() + limit + grace(limit)
        if self.alarm:
            signal.setitimer(signal.ITIMER_REAL, limit)

    def disarm(self) -> None:
        if self.alarm:
            signal.setitimer(signal.ITIMER_REAL, 0.0)
        if self.beat is not None:
            self.beat[1] = 0.0

    def call(self, phase: str, limit: float, fn: Callable, *args, position: int = -1,
             run_end: int = -1) -> tuple[Any, tuple[str, str] | None, float]:
        """``fn(*args)`` under ``limit`` seconds: ``(value, None, seconds)``, or ``(value or None,
        (status, message), seconds)`` with status ``timeout`` or ``error``. Never raises for the method's
        fault; re-raises the user's Ctrl-C."""
        t0 = time.perf_counter()
        try:
            try:
                self.arm(phase, limit, position, run_end)
                inside = time.perf_counter()
                try:
                    value = fn(*args)
                finally:
                    self.method_seconds += time.perf_counter() - inside
            finally:
                self.disarm()
        except CallTimeout:
            seconds = time.perf_counter() - t0
            return None, ("timeout", f"{phase} interrupted after {seconds:.3g} s: over the time limit of "
                                     f"{limit:g} s"), seconds
        except KeyboardInterrupt:
            if _user_interrupt:
                raise
            return None, ("error", f"{phase} raised KeyboardInterrupt (a method cannot stop the run):\n"
                                   + traceback.format_exc()), time.perf_counter() - t0
        except BaseException as exc:  # noqa: BLE001 - a method that raises (SystemExit included) is a row
            self.out_of_memory = self.out_of_memory or isinstance(exc, MemoryError)
            return None, ("error", traceback.format_exc()), time.perf_counter() - t0
        seconds = time.perf_counter() - t0
        if _user_interrupt:  # a Ctrl-C that the method swallowed
            raise KeyboardInterrupt
        if seconds > limit:
            return value, ("timeout", f"{phase} took {seconds:.3g} s: over the time limit of {limit:g} s"), seconds
        return value, None, seconds


def describe_exit(code: int | None) -> str:
    """A process's exit status as words: ``exit code 3`` or ``signal 11 (SIGSEGV)``."""
    if code is None:
        return "exit status unknown"
    if code < 0:
        try:
            return f"signal {-code} ({signal.Signals(-code).name})"
        except ValueError:
            return f"signal {-code}"
    return f"exit code {code}"


# --- worker processes -----------------------------------------------------------------------------------

PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> None:
    """End this process when ``parent_pid`` ends, however it ends: the kernel sends SIGKILL on Linux, and a
    daemon thread polling ``os.getppid()`` covers other systems (and a parent that died before this ran)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        os._exit(70)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(70)

    threading.Thread(target=watch, name="ldbench-parent-watch", daemon=True).start()


def _address_space() -> int | None:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


@contextlib.contextmanager
def memory_cap(extra_mb: float):
    """Within the block, this process may grow its address space by at most ``extra_mb`` MB (``RLIMIT_AS``;
    0: no cap); an allocation beyond it raises ``MemoryError``."""
    if not extra_mb:
        yield
        return
    import resource

    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    current = _address_space()
    if current is None:
        yield
        return
    cap = current + int(extra_mb * 2**20)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
