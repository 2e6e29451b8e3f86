"""Provenance of a run and identity of a method configuration (DESIGN section 7): git state, library
versions, the machine, and ``method_hash`` (what ``--resume`` compares to decide whether a row is current).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import importlib.metadata
import inspect
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ldbench.bench import __version__


# --- method identity ---------------------------------------------------------------------------------------

def _module_sources(cls: type) -> list[str]:
    sources = []
    for klass in cls.__mro__:
        if klass is object:
            continue
        try:
            sources.append(Path(inspect.getfile(klass)).read_text())
        except (TypeError, OSError):
            sources.append(f"{klass.__module__}.{klass.__qualname__}")
    return sources


def _param_bytes(value: Any) -> bytes:
    if isinstance(value, np.ndarray):
        return b"array" + str(value.shape).encode() + np.ascontiguousarray(value, dtype=float).tobytes()
    if callable(value):
        try:
            return inspect.getsource(value).encode()
        except (TypeError, OSError):
            return getattr(value, "__qualname__", repr(value)).encode()
    return repr(value).encode()


def method_hash(method) -> str:
    """12 hex digits over the source of the method's class hierarchy (its modules), its parameters and the
    versions of its solver libraries: a changed method gets a new hash and is rerun by ``--resume``."""
    h = hashlib.sha256()
    for text in _module_sources(type(method)):
        h.update(text.encode())
    h.update(method.key.encode())
    for key in sorted(method.params):
        h.update(key.encode() + b"=" + _param_bytes(method.params[key]))
    h.update(json.dumps(type(method).solver_versions(), sort_keys=True).encode())
    return h.hexdigest()[:12]


def params_json(method) -> str:
    """The method's parameters as a JSON object (arrays as lists, callables by name)."""
    return json.dumps({k: _param_text(v) for k, v in method.params.items()}, sort_keys=True)


def _param_text(value: Any):
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, np.ndarray):
        return value.tolist()
    if callable(value):
        return getattr(value, "__qualname__", "callable")
    return str(value)


# --- provenance --------------------------------------------------------------------------------------------

# Distributions whose versions are recorded (import name in the comment where it differs).
PROVENANCE_PACKAGES = (
    "numpy", "scipy", "pandas", "pyarrow", "cvxpy", "clarabel", "osqp", "qpsolvers", "daqp", "quadprog",
    "proxsuite", "piqp", "highspy", "ecos", "scs", "numba", "pin",  # pin: Pinocchio
    "example-robot-data-loaders", "example-robot-data", "dask", "distributed", "tqdm",
)


def _git(args: list[str], cwd: Path) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def git_state() -> dict[str, Any]:
    root = Path(__file__).resolve().parent.parent
    commit = _git(["rev-parse", "HEAD"], root)
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git(["status", "--porcelain", "--untracked-files=no"], root)
    return {"commit": commit, "dirty": bool(status)}


def _blas() -> Any:
    info: dict[str, Any] = {}
    try:
        import numpy
        config = numpy.show_config(mode="dicts")
        deps = config.get("Build Dependencies", {})
        info["numpy"] = {k: deps[k] for k in ("blas", "lapack") if k in deps}
    except Exception as exc:  # noqa: BLE001 - older numpy: no dict mode
        info["numpy"] = f"unavailable ({exc})"
    try:
        import threadpoolctl
        info["threadpoolctl"] = threadpoolctl.threadpool_info()
    except ImportError:
        pass
    return info


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance() -> dict[str, Any]:
    versions = {}
    for dist in PROVENANCE_PACKAGES:
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            continue
    return {
        "ldbench": __version__,
        "git": git_state(),
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "packages": versions,
        "blas": _blas(),
        "date": now(),
    }


def method_record(method, hash_: str) -> dict[str, Any]:
    def safe(call):
        try:
            return call()
        except Exception as exc:  # noqa: BLE001 - provenance must not end the run
            return f"unavailable ({type(exc).__name__}: {exc})"
    return {
        "key": method.key, "method": method.name, "method_hash": hash_, "params": json.loads(params_json(method)),
        "capabilities": sorted(getattr(method, "capabilities", ())),
        "settings": safe(method.settings), "solver_versions": safe(type(method).solver_versions),
        "module": type(method).__module__,
    }
