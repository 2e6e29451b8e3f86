"""The method plugin contract (DESIGN section 4): ``Method``, ``Solution``, ``BatchSolution``, statuses.

A method is a class derived from ``Method``. It is configured with keyword arguments whose names and
default values are its class attribute ``parameters``; values are converted to the type of the default
(strings from the CLI are parsed), and ``check_parameters`` may add range rules. ``solve(p)`` is the timed
region; ``prepare(p)`` builds whatever depends only on the problem's shape; ``solve_batch(ps)`` solves a
whole ``ProblemSet`` (vectorised where the method declares the capability ``batch``); ``reset()`` forgets
warm-start state (the runner calls it at the start of every trajectory).
"""

from __future__ import annotations

import enum
import functools
import hashlib
import importlib
import importlib.metadata
import marshal
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from ldbench import problems
from ldbench.problems.sets import coerce_value


class MethodError(ValueError):
    """A bad method name, parameter or value; or a method that breaks the contract."""


class Status(str, enum.Enum):
    SOLVED = "solved"          # the method answers; a method that ignores limits still says solved
    INFEASIBLE = "infeasible"  # the method proved that no f meets the limits
    FAILED = "failed"          # it gave up, or its answer is not trustworthy (e.g. a singular S)
    ERROR = "error"            # it raised; the runner fills this in with the traceback
    TIMEOUT = "timeout"        # it exceeded the runner's per-solve time limit

    def __str__(self) -> str:
        return self.value


STATUSES = tuple(s.value for s in Status)
_STATUS_VALUES = frozenset(STATUSES)

CAPABILITIES = frozenset({
    "force_limits",        # honours lower/upper bounds on f
    "torque_limits",       # honours joint-torque limits of instances with arms
    "weights",             # uses the instance's (or a given) weight vector
    "internal_reference",  # accepts a reference for its internal parameter (the S-inverse's eps = M f)
    "warm_start",          # uses the previous solve along a trajectory; reset() forgets it
    "batch",               # solve_batch is vectorised over the set, not a loop over solve
    "infeasibility",       # can prove infeasibility (returns status "infeasible")
    "contacts",            # keeps f_i in the friction cone of each contact (instances with contacts)
})


@dataclass
class Solution:
    """One answer: the stacked wrench ``f = [F1; n1; F2; n2]`` (12,) and an honest status."""

    f: np.ndarray
    status: str = Status.SOLVED.value
    eps: np.ndarray | None = None
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.f = np.asarray(self.f, dtype=float)
        # A plain str that is already a status value needs no Enum lookup (the lookup costs ~0.5 µs, a
        # tenth of a fast method's whole solve); anything else is validated and canonicalised.
        if self.status.__class__ is not str or self.status not in _STATUS_VALUES:
            self.status = Status(self.status).value
        if self.eps is not None:
            self.eps = np.asarray(self.eps, dtype=float)

    @classmethod
    def failure(cls, status: str, message: str, **info) -> "Solution":
        """A solution without an answer (f is NaN)."""
        return cls(np.full(12, np.nan), status, None, message, dict(info))


def _object_full(n: int, value: str) -> np.ndarray:
    # np.full(n, "solved", dtype=object) converts the value per element (~50 ns each); this shares one str.
    out = np.empty(n, dtype=object)
    out[:] = value
    return out


@dataclass
class BatchSolution:
    """Answers for a whole set: ``f`` (n, 12), ``status`` (n,) str, optional ``eps`` (n, 6), ``message``
    (n,) str, and ``info`` of per-instance arrays (n,) or set-wide scalars."""

    f: np.ndarray
    status: np.ndarray
    eps: np.ndarray | None = None
    message: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.f = np.asarray(self.f, dtype=float)
        n = self.f.shape[0]
        status = np.asarray(self.status, dtype=object)
        if status.ndim == 0:
            self.status = _object_full(n, Status(status.item()).value)
        else:
            # Validate each distinct value once (a batch of thousands usually holds one or two statuses).
            canonical = {s: Status(s).value for s in set(status.tolist())}
            if all(type(s) is str for s in canonical):
                self.status = status
            else:
                self.status = np.array([canonical[s] for s in status.tolist()], dtype=object)
        self.message = _object_full(n, "") if self.message is None else np.asarray(self.message, dtype=object)
        if self.eps is not None:
            self.eps = np.asarray(self.eps, dtype=float)

    def __len__(self) -> int:
        return self.f.shape[0]

    def __getitem__(self, i: int) -> Solution:
        info = {k: (v[i] if isinstance(v, np.ndarray) and v.shape[:1] == (len(self),) else v) for k, v in self.info.items()}
        eps = None if self.eps is None else self.eps[i]
        return Solution(self.f[i], self.status[i], eps, str(self.message[i]), info)

    @classmethod
    def from_solutions(cls, solutions: Sequence[Solution]) -> "BatchSolution":
        f = np.stack([s.f for s in solutions]) if solutions else np.zeros((0, 12))
        eps = None
        if solutions and all(s.eps is not None for s in solutions):
            eps = np.stack([s.eps for s in solutions])
        keys = sorted({k for s in solutions for k in s.info if np.isscalar(s.info[k])})
        info = {k: np.array([s.info.get(k, np.nan) for s in solutions]) for k in keys}
        return cls(f, np.array([s.status for s in solutions], dtype=object), eps,
                   np.array([s.message for s in solutions], dtype=object), info)


def _param_repr(value: Any, identify: bool = False) -> str:
    """A parameter value as text. With ``identify`` (configuration keys, settings) an array or a callable
    also gets a short digest of its content, so that two different values never share a key:
    ``array(12,)#3f2a9c1b``."""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, np.ndarray):
        if value.ndim == 1 and value.size <= 12 and value.dtype.kind in "fiu":
            # a short vector as the configuration string writes it (repr round-trips: a key per value)
            return "(" + ",".join(repr(float(v)) for v in value) + ")"
        text = "array" + str(value.shape).replace(" ", "")
        return f"{text}#{content_digest(value)}" if identify else text
    if callable(value):
        text = getattr(value, "__qualname__", "callable")
        return f"{text}#{content_digest(value)}" if identify else text
    return str(value)


def _digest_bytes(value: Any, depth: int = 0) -> bytes:
    """Bytes that identify ``value``'s content: an array's dtype, shape and data; a function's code,
    constants, defaults and closure; anything else by ``repr`` (by identity if that is all it has)."""
    if depth > 4:
        return b"..."
    if isinstance(value, np.ndarray):
        a = np.ascontiguousarray(value)
        return b"array" + a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()
    if isinstance(value, (list, tuple)):
        return b"(" + b",".join(_digest_bytes(v, depth + 1) for v in value) + b")"
    if isinstance(value, dict):
        return b"{" + b",".join(repr(k).encode() + b":" + _digest_bytes(v, depth + 1) for k, v in value.items()) + b"}"
    code = getattr(value, "__code__", None)
    if code is not None:
        parts = [marshal.dumps(code), _digest_bytes(getattr(value, "__defaults__", None) or (), depth + 1),
                 _digest_bytes(getattr(value, "__kwdefaults__", None) or {}, depth + 1)]
        for cell in getattr(value, "__closure__", None) or ():
            try:
                parts.append(_digest_bytes(cell.cell_contents, depth + 1))
            except ValueError:  # an empty cell
                parts.append(b"<empty>")
        return b"function" + b"|".join(parts)
    if isinstance(value, functools.partial):
        return b"partial" + b"|".join([_digest_bytes(value.func, depth + 1), _digest_bytes(value.args, depth + 1),
                                        _digest_bytes(value.keywords, depth + 1)])
    text = repr(value)
    if " at 0x" in text:  # the default object repr: only its identity tells two such values apart
        text = f"{type(value).__module__}.{type(value).__qualname__}@{id(value)}"
    return text.encode()


def content_digest(value: Any) -> str:
    """8 hex digits over the content of a parameter value (see ``_digest_bytes``)."""
    return hashlib.sha256(_digest_bytes(value)).hexdigest()[:8]


class Method:
    """Base class of every load-distribution method (see the module docstring)."""

    name: ClassVar[str] = ""
    summary: ClassVar[str] = ""
    parameters: ClassVar[Mapping[str, Any]] = {}
    # Optional: parameter -> tuple of accepted types (for example (str, np.ndarray, collections.abc.Callable))
    # for parameters that are not plain scalars. Such values are taken as given after an isinstance check;
    # a list is turned into an array where np.ndarray is accepted.
    parameter_types: ClassVar[Mapping[str, tuple[type, ...]]] = {}
    capabilities: ClassVar[frozenset[str]] = frozenset()
    requires: ClassVar[tuple[str, ...]] = ()
    # Distributions (pip names) of backends the method reaches through another library; their installed
    # versions are part of solver_versions().
    solver_distributions: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **params: Any) -> None:
        unknown = sorted(set(params) - set(self.parameters))
        if unknown:
            raise MethodError(
                f"{self.name}: unknown parameter {unknown[0]!r}; accepted: {self.describe_parameters()}"
            )
        values = dict(self.parameters)
        for key, value in params.items():
            values[key] = self._coerce(key, value)
        self.params: dict[str, Any] = values
        self.check_parameters()

    # --- configuration ------------------------------------------------------------------------------
    @classmethod
    def describe_parameters(cls) -> str:
        return ", ".join(f"{k}={_param_repr(v)}" for k, v in cls.parameters.items()) or "none"

    def _coerce(self, key: str, value: Any) -> Any:
        default = self.parameters[key]
        accepted = self.parameter_types.get(key)
        if accepted is not None:
            if isinstance(value, str) and type(default) in (bool, int, float):
                # A string from the CLI or a config is read as the default's type first (c1="0.7" -> 0.7);
                # a string that is not such a number stays a string if strings are accepted.
                try:
                    return coerce_value(value, default)
                except ValueError:
                    pass
            if isinstance(value, (list, tuple)) and np.ndarray in accepted:
                value = np.asarray(value, dtype=float)
            if isinstance(value, accepted):
                return value
            names = ", ".join(t.__name__ for t in accepted)
            raise MethodError(f"{self.name}: parameter {key}={_param_repr(value)!s} has the wrong type; accepted: {names}")
        try:
            return coerce_value(value, default)
        except ValueError as exc:
            raise MethodError(
                f"{self.name}: parameter {key}={value!r} is rejected ({exc}); accepted: {key} of type "
                f"{type(default).__name__} (default {default!r})"
            ) from None

    def check_parameters(self) -> None:
        """Range rules on ``self.params``; raise ``MethodError`` naming the parameter, value and rule."""

    @property
    def key(self) -> str:
        """Canonical configuration string, ``name[k=v,...]`` with every parameter that differs from its default;
        an array or callable value is written with a digest of its content (``weights=array(12,)#3f2a9c1b``),
        so that two different values give two keys."""
        changed = [(k, v) for k, v in self.params.items() if not _same(v, self.parameters[k])]
        if not changed:
            return self.name
        return f"{self.name}[{','.join(f'{k}={_param_repr(v, identify=True)}' for k, v in sorted(changed))}]"

    def __repr__(self) -> str:
        return f"<method {self.key}>"

    @classmethod
    def solver_versions(cls) -> dict[str, str]:
        """Versions of the libraries in ``requires`` and of the installed ``solver_distributions`` (for
        provenance and ``method_hash``)."""
        versions = {}
        for mod_name in cls.requires:
            try:
                mod = importlib.import_module(mod_name)
            except ImportError:
                versions[mod_name] = "missing"
                continue
            versions[mod_name] = str(getattr(mod, "__version__", "unknown"))
        for dist in cls.solver_distributions:
            try:
                versions[dist] = importlib.metadata.version(dist)
            except importlib.metadata.PackageNotFoundError:
                pass
        return versions

    def settings(self) -> dict[str, Any]:
        """The settings the method (and its solver) run with, for the report; by default its parameters."""
        return {k: _param_repr(v, identify=True) for k, v in self.params.items()}

    # --- the contract -------------------------------------------------------------------------------
    @staticmethod
    def warm_up() -> None:
        """Load or compile, once per process, what the family's calls would otherwise compile on first use
        (numba kernels with ``cache=True``). The runner calls it in its own process before any worker
        starts, so that the workers find the kernels in numba's cache instead of each compiling them. The
        default does nothing."""

    def prepare(self, p: problems.LoadProblem) -> None:
        """Build matrices or solver objects for instances shaped like ``p`` (untimed, or timed apart)."""

    def solve(self, p: problems.LoadProblem) -> Solution:  # pragma: no cover - abstract
        raise NotImplementedError(f"{self.name}: solve is not implemented")

    def solve_batch(self, ps: problems.ProblemSet) -> BatchSolution:
        """Answers for a whole set; the default loops over ``solve``, with ``reset`` at each trajectory start."""
        solutions: list[Solution | None] = [None] * len(ps)
        if len(ps):
            self.prepare(ps[0])
        for _, idx in ps.trajectories():
            self.reset()
            for i in idx:
                solutions[int(i)] = self.solve(ps[int(i)])
        return BatchSolution.from_solutions(solutions)  # type: ignore[arg-type]

    def reset(self) -> None:
        """Forget warm-start state."""

    def contact_facets(self) -> int | None:
        """With the capability ``contacts``: the number of sides of the inscribed friction pyramid the method
        enforces in place of the cone, or None when it enforces the exact cone (the default). The metrics
        compare a pyramid method with the reference of the same pyramid."""
        return None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and bool(np.array_equal(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    try:
        return bool(a == b) and type(a) is type(b)
    except Exception:  # noqa: BLE001 - exotic values compare unequal
        return False
