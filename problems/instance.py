"""Problem instances: ``LoadProblem``, ``Arms`` and ``ProblemSet`` (DESIGN section 3).

Every field is validated at construction; a bad value raises ``ProblemError`` naming the field, the value
and the rule. Arrays are stored read-only over an immutable buffer (numpy refuses to make them writeable
again), ``extra`` is a read-only mapping and the dataclasses are frozen, so an instance cannot be changed
through its public interface. A caller that must be sure nothing changed it (the harness, which hands
instances to untrusted methods) still compares fingerprints: Python cannot stop a write through
``__dict__``.
"""

from __future__ import annotations

import copyreg
import json
import math
from dataclasses import dataclass, field, fields
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from . import rigid_body
from .contact import Contact, as_contacts
from .errors import ProblemError  # defined apart so that problems.contact can raise it too

_REL_TOL = 1e-9


def _show(value) -> str:
    a = np.asarray(value)
    if a.size > 12:
        return f"array of shape {a.shape}"
    return np.array2string(a, precision=6, separator=", ") if a.ndim else repr(a.item())


def _frozen(a: np.ndarray) -> np.ndarray:
    """A float copy of ``a`` over an immutable ``bytes`` buffer: read-only, and ``setflags(write=True)``
    raises (numpy does not let an array that does not own its memory become writeable)."""
    a = np.asarray(a, dtype=float)
    return np.frombuffer(a.tobytes(order="C"), dtype=float).reshape(a.shape)


def _pack_state(state: Mapping) -> tuple[bytes, tuple, dict]:
    """An object's state for pickling: its float arrays in one buffer, ``layout`` giving each field in order
    (with its shape, or None for a field kept in ``rest``) and the other fields in ``rest``."""
    parts, layout, rest = [], [], {}
    for k, v in state.items():
        if type(v) is np.ndarray and v.dtype == np.float64:
            layout.append((k, v.shape))
            parts.append(v.reshape(-1))
        else:
            layout.append((k, None))
            rest[k] = v
    return (np.concatenate(parts).tobytes() if parts else b""), tuple(layout), rest


def _unpack_state(buf: bytes, layout: tuple, rest: dict) -> dict:
    data = np.frombuffer(buf, dtype=float)  # over the pickle's bytes: read-only, and cannot be made writeable
    state, i = {}, 0
    for k, shape in layout:
        if shape is None:
            state[k] = rest[k]
        else:
            n = math.prod(shape)
            state[k] = data[i:i + n].reshape(shape)
            i += n
    return state


def _restore(cls: type, buf: bytes, layout: tuple, rest: dict):
    """Rebuild a pickled instance (``LoadProblem``, ``Arms``) without validating it again: it was valid."""
    obj = object.__new__(cls)
    object.__setattr__(obj, "__dict__", _unpack_state(buf, layout, rest))
    return obj


def _restore_mapping(buf: bytes, layout: tuple, rest: dict) -> "ReadOnlyMapping":
    return ReadOnlyMapping(_unpack_state(buf, layout, rest))


class _Packed:
    """Pickling by ``_pack_state``: several times faster to unpickle than one array at a time (the harness
    unpickles a fresh copy of every instance for every method), and every array comes back read-only over
    the pickle's own buffer, also through ``copy.deepcopy``."""

    __slots__ = ()

    def __reduce__(self):
        return _restore, (type(self), *_pack_state(self.__dict__))


_REAL_KINDS = "iuf"  # numpy dtype kinds of real numbers (bool, complex, str and objects are not)
_REAL_RULE = "real numbers (int or float; not bool, str or complex)"


def _real(name: str, value) -> np.ndarray:
    """``value`` as an array of real numbers, or ``ProblemError`` naming ``name``."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nesting and the like
        raise ProblemError(f"{name}: {_clip(value)} is not an array of numbers ({exc})") from None
    if raw.dtype.kind == "O":
        try:  # a list of numpy scalars or of Python numbers of mixed types
            raw = np.asarray(raw.tolist())
        except (TypeError, ValueError):
            pass
    if raw.dtype.kind not in _REAL_KINDS:
        what = {"c": "complex", "b": "bool", "U": "str", "S": "bytes"}.get(raw.dtype.kind, f"of type {raw.dtype}")
        raise ProblemError(f"{name}: {_clip(value)} is {what}; the rule is {_REAL_RULE}")
    return raw


def _clip(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _real_scalar(name: str, value) -> float:
    """One real number (a Python or numpy int/float, or a 0-d array of one); bool and str are refused."""
    if isinstance(value, (bool, np.bool_, str, bytes)) or np.ndim(value) != 0:
        raise ProblemError(f"{name}: {_clip(value)} breaks the rule: a real number (int or float, not bool or str)")
    return float(_real(name, value))


def _array(name: str, value, shape: tuple[int, ...], *, allow_inf: bool = False) -> np.ndarray:
    a = _real(name, value).astype(float, copy=False)
    if a.shape != shape:
        raise ProblemError(f"{name}: shape {a.shape} is wrong; the rule is shape {shape}")
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if bad.any():
        rule = "no NaN" if allow_inf else "finite values (no NaN or inf)"
        raise ProblemError(f"{name}: {_show(a)} breaks the rule {rule}")
    return _frozen(a)


def _vector(name: str, value, n: int) -> np.ndarray:
    return _array(name, value, (n,))


def _check_inertia(K: np.ndarray) -> None:
    scale = max(float(np.abs(K).max()), np.finfo(float).tiny)
    if np.abs(K - K.T).max() > _REL_TOL * scale:
        raise ProblemError(f"inertia: {_show(K)} is not symmetric; the rule is K == K.T")
    moments = np.linalg.eigvalsh(K)
    if moments[0] <= 0.0:
        raise ProblemError(
            f"inertia: principal moments {_show(moments)} are not all > 0; the rule is K positive definite"
        )
    a, b, c = moments
    if c > (a + b) * (1.0 + _REL_TOL):
        raise ProblemError(
            f"inertia: principal moments {_show(moments)} break the triangle inequality "
            f"(largest {c:.6g} > sum of the others {a + b:.6g}); no rigid body has them"
        )


@dataclass(frozen=True, eq=False)
class Arms(_Packed):
    """The two serial arms of eq. 1 at one instant: ``tau_i = bias_i + J_i^T f_i``.

    ``J_i`` is the 6 x N_i geometric Jacobian of grasp point i in the world frame (linear rows first,
    Pinocchio ``LOCAL_WORLD_ALIGNED``), ``bias_i = D_i qdd_i + C_i``, ``tau_max_i`` the joint effort
    limits (> 0, inf for none). ``q, qd, qdd`` are the stacked joint states ``[q1; q2]`` (N1 + N2,),
    kept for provenance and validation; ``scene`` names the scene that produced them.
    """

    J1: np.ndarray
    J2: np.ndarray
    bias1: np.ndarray
    bias2: np.ndarray
    tau_max1: np.ndarray
    tau_max2: np.ndarray
    q: np.ndarray | None = None
    qd: np.ndarray | None = None
    qdd: np.ndarray | None = None
    scene: str = ""

    def __post_init__(self) -> None:
        dims = []
        for i in (1, 2):
            J = np.asarray(getattr(self, f"J{i}"), dtype=float)
            if J.ndim != 2 or J.shape[0] != 6 or J.shape[1] < 1:
                raise ProblemError(f"arms.J{i}: shape {J.shape} is wrong; the rule is shape (6, N{i}) with N{i} >= 1")
            n = J.shape[1]
            dims.append(n)
            object.__setattr__(self, f"J{i}", _array(f"arms.J{i}", J, (6, n)))
            object.__setattr__(self, f"bias{i}", _vector(f"arms.bias{i}", getattr(self, f"bias{i}"), n))
            tau = _array(f"arms.tau_max{i}", getattr(self, f"tau_max{i}"), (n,), allow_inf=True)
            if (tau <= 0).any():
                raise ProblemError(f"arms.tau_max{i}: {_show(tau)} breaks the rule tau_max > 0")
            object.__setattr__(self, f"tau_max{i}", tau)
        for name in ("q", "qd", "qdd"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _vector(f"arms.{name}", value, sum(dims)))
        object.__setattr__(self, "scene", str(self.scene))

    @property
    def dofs(self) -> tuple[int, int]:
        return self.J1.shape[1], self.J2.shape[1]

    def joint_torques(self, f) -> tuple[np.ndarray, np.ndarray]:
        """tau_i = bias_i + J_i^T f_i (eq. 1) for the stacked wrench f (12,)."""
        f = np.asarray(f, dtype=float)
        return self.bias1 + self.J1.T @ f[:6], self.bias2 + self.J2.T @ f[6:]


class ReadOnlyMapping(Mapping):
    """A mapping that cannot be changed in place (``LoadProblem.extra``); it pickles as a plain dict."""

    __slots__ = ("_view",)

    def __init__(self, data: Mapping | None = None) -> None:
        object.__setattr__(self, "_view", MappingProxyType(dict(data or {})))

    def __getitem__(self, key):
        return self._view[key]

    def __iter__(self):
        return iter(self._view)

    def __len__(self) -> int:
        return len(self._view)

    def __contains__(self, key) -> bool:
        return key in self._view

    def items(self):
        return self._view.items()

    def keys(self):
        return self._view.keys()

    def values(self):
        return self._view.values()

    def get(self, key, default=None):
        return self._view.get(key, default)

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is read-only")

    def __reduce__(self):
        return _restore_mapping, _pack_state(self._view)

    def __repr__(self) -> str:
        return repr(dict(self._view))


_LABELS = ("set", "name", "family")

# extra key of the virtual-mass share (the load share of the non-squeezing internal-force analysis,
# ``bench.grade.metrics``): arm 1 is given this fraction of the object's mass and inertia as its virtual mass
# and inertia at its grasp point, arm 2 the rest. Absent: an equal share (1/2).
VIRTUAL_MASS_SHARE = "virtual_mass_share"


@dataclass(frozen=True, eq=False)
class LoadProblem(_Packed):
    """One instance of the load-distribution problem ``L f = Y`` (eqs. 3-7).

    ``r1, r2`` point from each grasp point to the centre of mass; ``accel`` is the CoM acceleration,
    ``omega``/``alpha`` the angular velocity/acceleration, all in the world frame and SI units.
    ``lower``/``upper`` bound f = [F1; n1; F2; n2] (+-inf where unbounded), ``weights`` define the
    reference cost 1/2 f^T diag(w) f. ``extra`` holds named per-instance arrays a set attaches (for
    example the matrix M a sweep prescribes), as a read-only mapping; ``sweep`` and ``t`` are NaN when
    not used. An instance whose wrench ``Y`` would overflow is refused. ``contacts`` is None for a rigid
    grasp, or one ``Contact`` per arm (``problems.contact``): each hand then only presses on the object,
    and f_i must lie in that contact's friction cone.
    """

    mass: float
    inertia: np.ndarray
    r1: np.ndarray
    r2: np.ndarray
    accel: np.ndarray | None = None
    omega: np.ndarray | None = None
    alpha: np.ndarray | None = None
    gravity: np.ndarray | None = None
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    weights: np.ndarray | None = None
    arms: Arms | None = None
    set: str = ""
    name: str = ""
    family: str = ""
    sweep: float = math.nan
    t: float = math.nan
    extra: Mapping[str, np.ndarray] = field(default_factory=dict)
    contacts: tuple[Contact, Contact] | None = None

    def __post_init__(self) -> None:
        mass = _real_scalar("mass", self.mass)
        if not math.isfinite(mass) or mass <= 0.0:
            raise ProblemError(f"mass: {mass!r} breaks the rule mass > 0 and finite")
        set_ = object.__setattr__
        set_(self, "mass", mass)
        K = _array("inertia", self.inertia, (3, 3))
        _check_inertia(K)
        set_(self, "inertia", K)
        set_(self, "r1", _vector("r1", self.r1, 3))
        set_(self, "r2", _vector("r2", self.r2, 3))
        for name in ("accel", "omega", "alpha"):
            value = getattr(self, name)
            set_(self, name, _vector(name, np.zeros(3) if value is None else value, 3))
        set_(self, "gravity", _vector("gravity", rigid_body.STANDARD_GRAVITY if self.gravity is None else self.gravity, 3))
        lower = _array("lower", np.full(12, -np.inf) if self.lower is None else self.lower, (12,), allow_inf=True)
        upper = _array("upper", np.full(12, np.inf) if self.upper is None else self.upper, (12,), allow_inf=True)
        if (lower == np.inf).any():
            raise ProblemError(f"lower: {_show(lower)} breaks the rule lower < +inf")
        if (upper == -np.inf).any():
            raise ProblemError(f"upper: {_show(upper)} breaks the rule upper > -inf")
        bad = np.flatnonzero(lower > upper)
        if bad.size:
            j = int(bad[0])
            raise ProblemError(
                f"lower/upper: component {j} has lower {lower[j]!r} > upper {upper[j]!r}; the rule is lower <= upper"
            )
        set_(self, "lower", lower)
        set_(self, "upper", upper)
        weights = _vector("weights", np.ones(12) if self.weights is None else self.weights, 12)
        if (weights <= 0).any():
            raise ProblemError(f"weights: {_show(weights)} breaks the rule weights > 0")
        set_(self, "weights", weights)
        if self.arms is not None and not isinstance(self.arms, Arms):
            raise ProblemError(f"arms: {type(self.arms).__name__} is not an Arms")
        for name in _LABELS:
            value = getattr(self, name)
            if not isinstance(value, str):
                raise ProblemError(f"{name}: {value!r} breaks the rule: a label is a str")
        for name in ("sweep", "t"):
            set_(self, name, _real_scalar(name, getattr(self, name)))
        if not isinstance(self.extra, Mapping):
            raise ProblemError(f"extra: {type(self.extra).__name__} breaks the rule: a mapping of names to arrays")
        extra = {}
        for key, value in self.extra.items():
            if not isinstance(key, str) or not key.isidentifier():
                raise ProblemError(f"extra: key {key!r} breaks the rule: keys are identifiers")
            field_name = f"extra[{key!r}]"
            extra[key] = _array(field_name, value, _real(field_name, value).shape, allow_inf=True)
        if VIRTUAL_MASS_SHARE in extra:
            share = extra[VIRTUAL_MASS_SHARE]
            if share.shape not in ((), (1,)) or not 0.0 <= float(share.reshape(-1)[0]) <= 1.0:
                raise ProblemError(f"extra[{VIRTUAL_MASS_SHARE!r}]: {_show(share)} breaks the rule: one number "
                                   f"0 <= share <= 1 (arm 1's fraction of the object's mass and inertia as "
                                   f"virtual mass and inertia at its grasp point)")
        set_(self, "extra", ReadOnlyMapping(extra))
        set_(self, "contacts", as_contacts(self.contacts))
        # Y (eq. 4) sums products of at most three of these numbers: below 1e100 each, it cannot overflow.
        scale = max(mass, float(np.abs(np.concatenate([K.reshape(-1), self.accel, self.omega, self.alpha,
                                                        self.gravity])).max()))
        if scale >= 1e100:
            with np.errstate(all="ignore"):
                Y = rigid_body.object_wrench(mass, K, self.accel, self.omega, self.alpha, self.gravity)
            if not np.isfinite(Y).all():
                raise ProblemError(f"Y: the object wrench [m (a - g); K alpha + omega x (K omega)] (eq. 4) is "
                                   f"{_show(Y)}; the rule is finite values (mass, inertia and motion too large "
                                   f"for float64)")

    # Derived quantities (eqs. 4, 6, 7), cached on first use.
    @cached_property
    def L1(self) -> np.ndarray:
        return _frozen(rigid_body.grasp_matrix(self.r1))

    @cached_property
    def L2(self) -> np.ndarray:
        return _frozen(rigid_body.grasp_matrix(self.r2))

    @cached_property
    def L(self) -> np.ndarray:
        return _frozen(np.hstack([self.L1, self.L2]))

    @cached_property
    def Y(self) -> np.ndarray:
        return _frozen(rigid_body.object_wrench(self.mass, self.inertia, self.accel, self.omega, self.alpha, self.gravity))

    @cached_property
    def N(self) -> np.ndarray:
        """Null-space basis of L, ``[-inv(L1) L2; I]``."""
        return _frozen(rigid_body.null_space(self.r1, self.r2))

    @property
    def has_limits(self) -> bool:
        return bool(np.isfinite(self.lower).any() or np.isfinite(self.upper).any() or self.has_torque_limits
                    or self.contacts is not None)

    @property
    def has_force_limits(self) -> bool:
        return bool(np.isfinite(self.lower).any() or np.isfinite(self.upper).any())

    @property
    def has_torque_limits(self) -> bool:
        a = self.arms
        return a is not None and bool(np.isfinite(a.tau_max1).any() or np.isfinite(a.tau_max2).any())

    def replace(self, **changes) -> "LoadProblem":
        """A copy with some fields changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return LoadProblem(**values)


# ----------------------------------------------------------------------------------------------------
# ProblemSet

_VECTOR_FIELDS = ("r1", "r2", "accel", "omega", "alpha", "gravity")
_ARM_ARRAYS = ("J1", "J2", "bias1", "bias2", "tau_max1", "tau_max2")
_ARM_STATES = ("q", "qd", "qdd")
_FORMAT = "ldbench-problemset-1"


def _json_safe(value):
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _contact_columns(problems: Sequence[LoadProblem]) -> dict[str, np.ndarray]:
    """The npz columns of the contacts: presence, normal, mu, half-sizes and axis_x (NaN when None)."""
    n = len(problems)
    cols = {"contacts_present": np.zeros(n, dtype=bool), "contacts_normal": np.full((n, 2, 3), np.nan),
            "contacts_mu": np.full((n, 2), np.nan), "contacts_half": np.full((n, 2, 2), np.nan),
            "contacts_axis": np.full((n, 2, 3), np.nan)}
    for k, p in enumerate(problems):
        if p.contacts is None:
            continue
        cols["contacts_present"][k] = True
        for i, c in enumerate(p.contacts):
            cols["contacts_normal"][k, i] = c.normal
            cols["contacts_mu"][k, i] = c.mu
            cols["contacts_half"][k, i] = (c.half_x, c.half_y)
            if c.axis_x is not None:
                cols["contacts_axis"][k, i] = c.axis_x
    return cols


_CONTACT_ENTRIES = ("contacts_present", "contacts_normal", "contacts_mu", "contacts_half", "contacts_axis")


def _contacts_at(cols: Mapping[str, np.ndarray], k: int) -> tuple[Contact, Contact] | None:
    if "contacts_present" not in cols or not bool(cols["contacts_present"][k]):
        return None
    out = []
    for i in range(2):
        axis = cols["contacts_axis"][k, i]
        out.append(Contact(cols["contacts_normal"][k, i], cols["contacts_mu"][k, i], *cols["contacts_half"][k, i],
                           axis_x=None if np.isnan(axis).all() else axis))
    return out[0], out[1]


_FIELD_NAMES = tuple(f.name for f in fields(LoadProblem))
DERIVED = tuple(k for k, v in vars(LoadProblem).items() if isinstance(v, cached_property))  # L1, L2, L, Y, N
_FEW_POSITIONS = 8  # share_derived computes the five for given positions alone when they are < 1/8 of the set
_COLUMN_FLOATS = ("mass", "inertia", *_VECTOR_FIELDS, "lower", "upper", "weights", "sweep", "t")
_COLUMN_SHAPES = {"mass": (), "inertia": (3, 3), **{k: (3,) for k in _VECTOR_FIELDS}, "lower": (12,),
                  "upper": (12,), "weights": (12,), "sweep": (), "t": ()}


def _column_defaults(n: int) -> dict[str, np.ndarray]:
    """What ``LoadProblem`` puts in a field left out (None), for n instances."""
    return {"accel": np.zeros((n, 3)), "omega": np.zeros((n, 3)), "alpha": np.zeros((n, 3)),
            "gravity": np.broadcast_to(np.asarray(rigid_body.STANDARD_GRAVITY, dtype=float), (n, 3)),
            "lower": np.full((n, 12), -np.inf), "upper": np.full((n, 12), np.inf), "weights": np.ones((n, 12)),
            "sweep": np.full(n, np.nan), "t": np.full(n, np.nan)}


def _frozen_column(a: np.ndarray) -> np.ndarray:
    """``a`` over an immutable buffer (as ``_frozen``, for any dtype: labels are str columns)."""
    a = np.ascontiguousarray(a)
    return np.frombuffer(a.tobytes(), dtype=a.dtype).reshape(a.shape)


def _restore_set(name: str, options: dict, meta: dict, packed: tuple) -> "ProblemSet":
    columns = {}
    for key, dtype, shape, buf in packed:
        target = columns
        for part in key[:-1]:
            target = target.setdefault(part, {})
        target[key[-1]] = np.frombuffer(buf, dtype=dtype).reshape(shape)  # read-only over the pickle's bytes
    return ProblemSet._from_columns(name, columns, options, meta)


class ProblemSet(Sequence[LoadProblem]):
    """An ordered, named collection of ``LoadProblem`` with stacked (struct-of-arrays) views.

    ``options`` are the options the set was built with; ``meta`` is free JSON-compatible metadata
    (description, construction rule, measured fractions). Trajectory sets keep instances in time order,
    grouped by ``name``.

    A set is made from instances (``ProblemSet(name, problems)``) or from stacked arrays
    (``ProblemSet.from_arrays``), validated at once with the rules of ``LoadProblem``. A set made from
    arrays keeps only the arrays: ``s[i]`` makes instance i on first use as a light view on them (its
    fields are views of the stacked rows, nothing is validated again) and keeps it, so that ``s[i] is
    s[i]``; slices, pickles and ``save`` work on the arrays and build no instance.
    """

    def __init__(self, name: str, problems: Sequence[LoadProblem], options: Mapping[str, Any] | None = None,
                 meta: Mapping[str, Any] | None = None) -> None:
        self.name = str(name)
        self._problems: tuple[LoadProblem, ...] | None = tuple(problems)
        self._columns: dict | None = None
        for i, p in enumerate(self._problems):
            if not isinstance(p, LoadProblem):
                raise ProblemError(f"problems[{i}]: {type(p).__name__} is not a LoadProblem")
        self._set_labels(options, meta)

    def _set_labels(self, options, meta) -> None:
        self.options = dict(options or {})
        self.meta = dict(meta or {})
        try:
            json.dumps(_json_safe(self.options)), json.dumps(_json_safe(self.meta))
        except (TypeError, ValueError) as exc:
            raise ProblemError(f"options/meta of set {self.name!r} are not JSON-compatible ({exc})") from None

    @classmethod
    def from_arrays(cls, name: str, columns: Mapping[str, Any], options: Mapping[str, Any] | None = None,
                    meta: Mapping[str, Any] | None = None) -> "ProblemSet":
        """A set from stacked fields, one row per instance: ``mass`` (n,), ``inertia`` (n, 3, 3), ``r1``,
        ``r2`` and optionally ``accel``, ``omega``, ``alpha``, ``gravity`` (n, 3), ``lower``, ``upper``,
        ``weights`` (n, 12), ``sweep``, ``t`` (n,), the labels ``set``, ``name``, ``family`` (n,) str,
        ``extra`` (a mapping of names to (n, ...) arrays), ``arms`` (a mapping of the ``Arms`` fields,
        stacked: ``J1`` (n, 6, N1), ..., ``scene`` (n,) str) and ``contacts`` (the columns ``save`` writes:
        ``contacts_present``, ``contacts_normal``, ``contacts_mu``, ``contacts_half``, ``contacts_axis``).
        Every rule of ``LoadProblem`` is checked on all rows at once; the first instance that breaks one
        raises the ``ProblemError`` it raises alone, prefixed with ``instance i: ``."""
        return cls._from_columns(name, validate_columns(columns), options, meta)

    @classmethod
    def _from_columns(cls, name: str, columns: dict, options, meta, root=None) -> "ProblemSet":
        """A set over validated ``columns``; ``root`` = (columns, views, positions) of the set it was taken
        from, whose instances it shares (``s[[1, 3]][0] is s[1]``)."""
        self = object.__new__(cls)
        self.name = str(name)
        self._problems = None
        columns.setdefault("extra", {})  # an empty mapping leaves no trace in a pickle
        self._columns = columns
        n = len(columns["mass"])
        self._root = root if root is not None else (columns, [None] * n, np.arange(n))
        self._set_labels(options, meta)
        return self

    @property
    def problems(self) -> tuple[LoadProblem, ...]:
        """Every instance (made now from the arrays if the set was made from arrays)."""
        if self._problems is None:
            self._problems = tuple(self[i] for i in range(len(self)))
        return self._problems

    @property
    def columns(self) -> Mapping[str, Any] | None:
        """The stacked fields of a set made from arrays (``from_arrays``), None for a set made from instances."""
        return None if self._columns is None else MappingProxyType(self._columns)

    def __reduce__(self):
        if self._columns is None:
            return copyreg.__newobj__, (type(self),), self.__dict__
        packed = []

        def walk(prefix, mapping):
            for key, value in mapping.items():
                if isinstance(value, Mapping):
                    walk((*prefix, key), value)
                else:
                    a = np.ascontiguousarray(value)
                    packed.append(((*prefix, key), a.dtype.str, a.shape, a.tobytes()))

        walk((), self._columns)
        return _restore_set, (self.name, self.options, self.meta, tuple(packed))

    def __len__(self) -> int:
        return len(self._problems) if self._problems is not None else len(self._columns["mass"])

    def __iter__(self) -> Iterator[LoadProblem]:
        if self._problems is not None:
            return iter(self._problems)
        return (self[i] for i in range(len(self)))

    def __getitem__(self, index):
        if isinstance(index, (int, np.integer)):
            if self._problems is not None:
                return self._problems[index]
            i = range(len(self))[index]  # IndexError and negative indices as for a tuple
            columns, views, positions = self._root
            k = int(positions[i])
            view = views[k]
            if view is None:
                view = views[k] = instance_view(columns, k)
                if self.__dict__.get("_derived_rows"):  # the derived arrays the set has computed (share_derived)
                    state, at = self.__dict__, self.__dict__.get("_derived_at", {}).get(i)
                    some = state.get("_derived_some", {}) if at is not None else {}  # for a few positions only
                    for name in DERIVED:  # in one order, whichever array a field comes from
                        if name in state:
                            view.__dict__[name] = state[name][i]
                        elif name in some:
                            view.__dict__[name] = some[name][at]
            return view
        if self._columns is not None:
            if isinstance(index, slice):
                rows = index
            else:
                rows = np.asarray(index)
                if rows.dtype == bool:
                    rows = np.flatnonzero(rows)
                rows = rows.astype(np.intp, copy=False)
                range(len(self))[int(rows.min())] if rows.size else None  # noqa: B018 - IndexError as above
                range(len(self))[int(rows.max())] if rows.size else None  # noqa: B018
            columns, views, positions = self._root
            return ProblemSet._from_columns(self.name, take_columns(self._columns, rows), self.options, self.meta,
                                            (columns, views, positions[rows]))
        if isinstance(index, slice):
            chosen = self._problems[index]
        else:
            idx = np.asarray(index)
            if idx.dtype == bool:
                idx = np.flatnonzero(idx)
            chosen = [self._problems[int(i)] for i in idx]
        return ProblemSet(self.name, chosen, self.options, self.meta)

    def share_derived(self, compute: bool = False, positions=None) -> "ProblemSet":
        """From now on, the instances of a set kept as columns that are made (``s[i]``) take those of their
        derived quantities ``L1, L2, L, Y, N`` (eqs. 4, 6, 7) that the set has computed for all its instances
        (``s.L``, ...; ``compute``: all five, now) as rows of the set's, instead of computing their own: the
        same numbers bit for bit (the stacked functions of ``rigid_body`` do per row what they do for one
        instance), made once per set instead of once per instance. Worth it where many instances are made
        (a piece of work solved call by call). ``positions`` (with ``compute``): only these instances will
        be made; where they are a small part of the set, the five are computed for them alone (stacked on
        their rows), and the others compute their own. Returns the set."""
        if self._columns is None:
            return self
        self._derived_rows = True
        if not compute:
            return self
        missing = [name for name in DERIVED if name not in self.__dict__]
        if positions is not None and missing and len(positions) * _FEW_POSITIONS < len(self):
            positions = np.unique(np.arange(len(self))[np.asarray(positions, dtype=np.intp)])  # as s[i] takes them
            some = self[positions]
            self.__dict__["_derived_some"] = {name: getattr(some, name) for name in missing}
            self.__dict__["_derived_at"] = {int(i): k for k, i in enumerate(positions)}
            return self
        for name in missing:
            getattr(self, name)
        return self

    def slice(self, start: int, stop: int) -> "ProblemSet":
        """Instances ``start`` to ``stop - 1`` (``s[start:stop]``)."""
        return self[int(start):int(stop)]

    def __repr__(self) -> str:
        return f"ProblemSet({self.name!r}, {len(self)} instances, options={self.options})"

    # --- stacked views ------------------------------------------------------------------------------
    def _stack(self, attr: str) -> np.ndarray:
        if self._columns is not None:
            return self._columns[attr]
        if not self.problems:
            raise ProblemError(f"set {self.name!r} is empty; nothing to stack for {attr}")
        return _frozen(np.stack([getattr(p, attr) for p in self.problems]))

    @cached_property
    def mass(self) -> np.ndarray:
        if self._columns is not None:
            return self._columns["mass"]
        return _frozen(np.array([p.mass for p in self.problems], dtype=float))

    @cached_property
    def inertia(self) -> np.ndarray:
        return self._stack("inertia")

    r1 = cached_property(lambda self: self._stack("r1"))
    r2 = cached_property(lambda self: self._stack("r2"))
    accel = cached_property(lambda self: self._stack("accel"))
    omega = cached_property(lambda self: self._stack("omega"))
    alpha = cached_property(lambda self: self._stack("alpha"))
    gravity = cached_property(lambda self: self._stack("gravity"))
    lower = cached_property(lambda self: self._stack("lower"))
    upper = cached_property(lambda self: self._stack("upper"))
    weights = cached_property(lambda self: self._stack("weights"))

    @cached_property
    def sweep(self) -> np.ndarray:
        if self._columns is not None:
            return self._columns["sweep"]
        return _frozen(np.array([p.sweep for p in self.problems], dtype=float))

    @cached_property
    def t(self) -> np.ndarray:
        if self._columns is not None:
            return self._columns["t"]
        return _frozen(np.array([p.t for p in self.problems], dtype=float))

    def _labels(self, name: str) -> np.ndarray:
        if self._columns is not None:
            return self._columns[name]
        return np.array([getattr(p, name) for p in self.problems], dtype=str)

    @cached_property
    def names(self) -> np.ndarray:
        return self._labels("name")

    @cached_property
    def families(self) -> np.ndarray:
        return self._labels("family")

    @cached_property
    def L1(self) -> np.ndarray:
        return _frozen(rigid_body.grasp_matrix(self.r1))

    @cached_property
    def L2(self) -> np.ndarray:
        return _frozen(rigid_body.grasp_matrix(self.r2))

    @cached_property
    def L(self) -> np.ndarray:
        return _frozen(np.concatenate([self.L1, self.L2], axis=-1))

    @cached_property
    def Y(self) -> np.ndarray:
        return _frozen(rigid_body.object_wrench(self.mass, self.inertia, self.accel, self.omega, self.alpha, self.gravity))

    @cached_property
    def N(self) -> np.ndarray:
        return _frozen(rigid_body.null_space(self.r1, self.r2))

    @property
    def has_arms(self) -> bool:
        if self._columns is not None:
            return "arms" in self._columns and len(self) > 0
        return bool(self.problems) and all(p.arms is not None for p in self.problems)

    def arm_array(self, attr: str) -> np.ndarray:
        """A stacked ``Arms`` field (for example ``"J1"``, (n, 6, N1)); every instance must have arms of one shape."""
        if not self.has_arms:
            raise ProblemError(f"set {self.name!r}: not every instance has arms, so arms.{attr} cannot be stacked")
        if self._columns is not None:
            if attr not in self._columns["arms"]:
                raise ProblemError(f"set {self.name!r}: arms.{attr} is not set")
            return self._columns["arms"][attr]
        try:
            return _frozen(np.stack([getattr(p.arms, attr) for p in self.problems]))
        except ValueError:
            raise ProblemError(f"set {self.name!r}: arms.{attr} differs in shape between instances") from None

    @property
    def arm_dofs(self) -> list[tuple[int, int] | None]:
        """Per instance the joint counts (N1, N2) of its arms, None where it has none."""
        if self._columns is not None:
            dofs = (self._columns["arms"]["J1"].shape[2], self._columns["arms"]["J2"].shape[2]) if self.has_arms else None
            return [dofs] * len(self)
        return [None if p.arms is None else p.arms.dofs for p in self.problems]

    def extra_array(self, key: str) -> np.ndarray:
        """The stacked ``extra[key]`` of every instance."""
        if self._columns is not None:
            if key not in self._columns["extra"]:
                raise ProblemError(f"set {self.name!r}: extra[{key!r}] is missing on some instance")
            return self._columns["extra"][key]
        try:
            return _frozen(np.stack([p.extra[key] for p in self.problems]))
        except KeyError:
            raise ProblemError(f"set {self.name!r}: extra[{key!r}] is missing on some instance") from None

    @property
    def has_contacts(self) -> bool:
        if self._columns is not None:
            return "contacts" in self._columns and bool(self._columns["contacts"]["contacts_present"].any())
        return any(p.contacts is not None for p in self.problems)

    @cached_property
    def contact_arrays(self) -> dict[str, np.ndarray]:
        """The contacts stacked (``problems.contact``): ``present`` (n,) bool, ``frame`` (n, 2, 3, 3) (rows
        t1, t2, n of each arm's contact frame), ``mu`` (n, 2), ``half`` (n, 2, 2) (half_x, half_y), NaN where
        an instance has no contacts."""
        n = len(self)
        if self._columns is not None and not self.has_contacts:
            present, with_contacts = np.zeros(n, dtype=bool), ()
        else:
            present = np.array([p.contacts is not None for p in self], dtype=bool)
            with_contacts = np.flatnonzero(present)
        out = {"present": present, "frame": np.full((n, 2, 3, 3), np.nan), "mu": np.full((n, 2), np.nan),
               "half": np.full((n, 2, 2), np.nan)}
        for k in with_contacts:
            for i, c in enumerate(self[int(k)].contacts):
                out["frame"][k, i] = c.frame
                out["mu"][k, i] = c.mu
                out["half"][k, i] = (c.half_x, c.half_y)
        for a in out.values():
            a.setflags(write=False)
        return out

    @property
    def is_trajectory(self) -> bool:
        return len(self) > 0 and bool(np.isfinite(self.t).all())

    def trajectories(self) -> list[tuple[str, np.ndarray]]:
        """The trajectories in order: (name, indices of its instances in time order)."""
        order: dict[str, list[int]] = {}
        for i, name in enumerate(self.names.tolist()):
            order.setdefault(name, []).append(i)
        return [(name, np.asarray(idx)) for name, idx in order.items()]

    # --- npz io -------------------------------------------------------------------------------------
    def to_columns(self) -> dict[str, Any]:
        """The set as stacked fields, in the form ``from_arrays`` takes (``ProblemError`` where the instances
        cannot be stacked: extra keys, arms or arm states on only some of them)."""
        if self._columns is not None:
            return self._columns
        if not len(self):
            raise ProblemError(f"set {self.name!r} is empty; nothing to stack")
        cols: dict[str, Any] = {k: getattr(self, k) for k in _COLUMN_FLOATS}
        cols.update({k: self._labels(k) for k in _LABELS})
        keys = sorted(self.problems[0].extra)
        if any(sorted(p.extra) != keys for p in self.problems):
            raise ProblemError(f"set {self.name!r}: extra keys differ between instances; cannot save")
        cols["extra"] = {key: self.extra_array(key) for key in keys}
        with_arms = [p.arms is not None for p in self.problems]
        if any(with_arms) and not all(with_arms):
            raise ProblemError(f"set {self.name!r}: only some instances have arms; cannot save")
        if all(with_arms):
            arms = {name: self.arm_array(name) for name in _ARM_ARRAYS}
            for name in _ARM_STATES:
                present = [getattr(p.arms, name) is not None for p in self.problems]
                if all(present):
                    arms[name] = self.arm_array(name)
                elif any(present):
                    raise ProblemError(f"set {self.name!r}: arms.{name} is set on only some instances")
            arms["scene"] = np.array([p.arms.scene for p in self.problems], dtype=str)
            cols["arms"] = arms
        if self.has_contacts:
            cols["contacts"] = _contact_columns(self.problems)
        return cols

    def save(self, path) -> Path:
        """Write the set to ``path`` (.npz, no pickle); ``ProblemSet.load`` restores it bit for bit."""
        path = Path(path)
        n = len(self)
        arrays: dict[str, np.ndarray] = {
            "format": np.array(_FORMAT),
            "set_name": np.array(self.name),
            "options_json": np.array(json.dumps(_json_safe(self.options), sort_keys=True)),
            "meta_json": np.array(json.dumps(_json_safe(self.meta), sort_keys=True)),
            "count": np.array(n),
        }
        if n:
            cols = self.to_columns()
            arrays.update({k: cols[k] for k in _COLUMN_FLOATS})
            arrays.update({f"label_{k}": cols[k] for k in _LABELS})
            arrays.update({f"extra_{k}": v for k, v in cols["extra"].items()})
            arrays.update({f"arms_{k}": v for k, v in cols.get("arms", {}).items()})
            arrays.update(cols.get("contacts", {}))
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path) -> "ProblemSet":
        """Read a set written by ``save``. A file that is not one, or is damaged or inconsistent, raises
        ``ProblemError`` naming the file and what is wrong with it."""
        path = Path(path)
        where = f"problem file {str(path)!r}"
        try:
            data = np.load(path, allow_pickle=False)
        except FileNotFoundError:
            raise ProblemError(f"{where}: no such file") from None
        except Exception as exc:  # noqa: BLE001 - zipfile, zlib, OS and numpy errors of a damaged file
            raise ProblemError(f"{where}: cannot be read as .npz ({type(exc).__name__}: {exc})") from None
        if not hasattr(data, "files"):  # a bare .npy array
            raise ProblemError(f"{where}: not an ldbench problem set (format {_FORMAT}): it holds one array, not an .npz archive")
        try:
            with data:
                return cls._from_arrays(data, where)
        except ProblemError:
            raise
        except Exception as exc:  # noqa: BLE001 - a damaged member: BadZipFile, zlib.error, EOFError, ...
            raise ProblemError(f"{where}: is damaged ({type(exc).__name__}: {exc})") from None

    @classmethod
    def _from_arrays(cls, data, where: str) -> "ProblemSet":
        def entry(key: str) -> np.ndarray:
            if key not in data.files:
                raise ProblemError(f"{where}: entry {key!r} is missing")
            return data[key]

        def text(key: str) -> str:
            value = entry(key)
            if value.shape != () or value.dtype.kind != "U":
                raise ProblemError(f"{where}: entry {key!r} breaks the rule: one string")
            return str(value)

        def json_entry(key: str) -> dict:
            try:
                value = json.loads(text(key))
            except json.JSONDecodeError as exc:
                raise ProblemError(f"{where}: entry {key!r} is not valid JSON ({exc})") from None
            if not isinstance(value, dict):
                raise ProblemError(f"{where}: entry {key!r} breaks the rule: a JSON object")
            return value

        if "format" not in data.files or text("format") != _FORMAT:
            raise ProblemError(f"{where}: not an ldbench problem set (format {_FORMAT})")
        count = entry("count")
        if count.shape != () or count.dtype.kind not in "iu" or int(count) < 0:
            raise ProblemError(f"{where}: entry 'count' = {_clip(count.tolist())} breaks the rule: an integer >= 0")
        n = int(count)
        name = text("set_name")
        options, meta = json_entry("options_json"), json_entry("meta_json")
        if not n:
            return cls(name, [], options, meta)
        per_instance = ["mass", "inertia", *_VECTOR_FIELDS, "lower", "upper", "weights", "sweep", "t",
                        *(f"label_{k}" for k in _LABELS)]
        cols = {k: entry(k) for k in per_instance}
        extra_keys = [k[len("extra_"):] for k in data.files if k.startswith("extra_")]
        cols.update({f"extra_{k}": data[f"extra_{k}"] for k in extra_keys})
        has_arms = "arms_J1" in data.files
        if has_arms:
            cols.update({f"arms_{a}": entry(f"arms_{a}") for a in (*_ARM_ARRAYS, "scene")})
            cols.update({f"arms_{a}": data[f"arms_{a}"] for a in _ARM_STATES if f"arms_{a}" in data.files})
        if "contacts_present" in data.files:
            cols.update({k: entry(k) for k in _CONTACT_ENTRIES})
        for key, value in cols.items():
            if value.ndim == 0 or value.shape[0] != n:
                rows = "no rows" if value.ndim == 0 else f"{value.shape[0]} rows"
                raise ProblemError(f"{where}: entry {key!r} has {rows} but count is {n}; the rule is one row per instance")
        columns: dict[str, Any] = {k: cols[k] for k in per_instance[:-3]}
        columns.update({k: cols[f"label_{k}"] for k in _LABELS})
        columns["extra"] = {k: cols[f"extra_{k}"] for k in extra_keys}
        if has_arms:
            columns["arms"] = {a: cols[f"arms_{a}"] for a in (*_ARM_ARRAYS, *_ARM_STATES, "scene") if f"arms_{a}" in cols}
        if "contacts_present" in cols:
            columns["contacts"] = {k: cols[k] for k in _CONTACT_ENTRIES}
        try:
            return cls.from_arrays(name, columns, options, meta)
        except ProblemError as exc:
            raise ProblemError(f"{where}: {exc}") from None


# ----------------------------------------------------------------------------------------------------
# Sets as stacked arrays
#
# Sets as stacked arrays (``ProblemSet.from_arrays``): validation of all rows at once, instances made on
# demand as light views on the rows, and row selection.
#
# ``validate_columns`` applies the rules of ``LoadProblem`` (DESIGN section 3) to every row at once. The
# array tests are a little wider than the rules (a symmetry or triangle-inequality excess of half the
# tolerance already counts), so that no row that breaks a rule can pass them through rounding; the first
# row they single out is then built as a ``LoadProblem``, whose own validation decides and gives the
# message, prefixed with ``instance i: ``. A row the tests single out wrongly is built, found valid and
# passed over, so the set accepts exactly the rows ``LoadProblem`` accepts.

_ARM_FIELD_NAMES = (*_ARM_ARRAYS, *_ARM_STATES, "scene")
_OVERFLOW_SCALE = 1e100  # as LoadProblem: below it, Y (eq. 4) cannot overflow


def _float_column(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    a = _real(name, value).astype(float, copy=False)
    if a.ndim != 1 + len(shape) or a.shape[1:] != shape:
        raise ProblemError(f"{name}: rows of shape {a.shape[1:]} are wrong; the rule is shape {shape} "
                           f"(one row per instance)")
    return a


def _rows_shape_check(name: str, a: np.ndarray, n: int) -> None:
    if a.ndim == 0 or a.shape[0] != n:
        have = "no rows" if a.ndim == 0 else f"{a.shape[0]} rows"
        raise ProblemError(f"{name}: {have}; the rule is one row per instance ({n}, from mass)")


def _any_row(mask: np.ndarray) -> np.ndarray:
    return mask.reshape(mask.shape[0], -1).any(axis=1)


def validate_columns(columns: Mapping[str, Any]) -> dict[str, Any]:
    """The columns checked (see the comment that opens this section) and stored over immutable buffers, defaults filled in."""
    if "mass" not in columns:
        raise ProblemError("mass: missing; the rule is one mass per instance (an array of shape (n,))")
    known = {*_COLUMN_SHAPES, *_LABELS, "extra", "arms", "contacts"}
    unknown = sorted(set(columns) - known)
    if unknown:
        raise ProblemError(f"{unknown[0]}: not a field; the fields are {', '.join(sorted(known))}")
    mass = _float_column("mass", columns["mass"], ())
    n = mass.shape[0]
    defaults = _column_defaults(n)
    raw: dict[str, Any] = {}
    for name in _COLUMN_FLOATS:
        value = columns.get(name)
        if value is None:
            if name in ("r1", "r2", "inertia"):
                raise ProblemError(f"{name}: missing; the rule is one row per instance")
            value = defaults[name]
        a = _float_column(name, value, _COLUMN_SHAPES[name])
        _rows_shape_check(name, a, n)
        raw[name] = a
    for name in _LABELS:
        value = columns.get(name)
        a = np.full(n, "", dtype=str) if value is None else np.asarray(value)
        _rows_shape_check(name, a, n)
        raw[name] = a
    extra = {}
    for key, value in dict(columns.get("extra") or {}).items():
        if not isinstance(key, str) or not key.isidentifier():
            raise ProblemError(f"extra: key {key!r} breaks the rule: keys are identifiers")
        a = _real(f"extra[{key!r}]", value).astype(float, copy=False)
        _rows_shape_check(f"extra[{key!r}]", a, n)
        extra[key] = a
    raw["extra"] = extra
    arms = columns.get("arms")
    if arms is not None:
        raw["arms"] = _arm_columns(arms, n)
    contacts = columns.get("contacts")
    if contacts is not None:
        raw["contacts"] = {k: np.asarray(contacts[k]) for k in _CONTACT_ENTRIES}
        for k, a in raw["contacts"].items():
            _rows_shape_check(k, a, n)

    suspect = _suspects(raw, n) if n else np.zeros(0, dtype=bool)
    for i in np.flatnonzero(suspect):
        try:
            _instance(raw, int(i), validated=False)
        except ProblemError as exc:
            raise ProblemError(f"instance {int(i)}: {exc}") from None
    if "contacts" in raw:  # the contacts' own rules (problems.contact), row by row: contact sets are small
        for i in np.flatnonzero(raw["contacts"]["contacts_present"]):
            try:
                _contacts_at(raw["contacts"], int(i))
            except ProblemError as exc:
                raise ProblemError(f"instance {int(i)}: {exc}") from None
    return _freeze(raw)


def _arm_columns(arms: Mapping[str, Any], n: int) -> dict[str, np.ndarray]:
    unknown = sorted(set(arms) - set(_ARM_FIELD_NAMES))
    if unknown:
        raise ProblemError(f"arms.{unknown[0]}: not a field of Arms; the fields are {', '.join(_ARM_FIELD_NAMES)}")
    out = {}
    dims = []
    for i in (1, 2):
        if f"J{i}" not in arms:
            raise ProblemError(f"arms.J{i}: missing; the rule is shape (n, 6, N{i}) with N{i} >= 1")
        J = _real(f"arms.J{i}", arms[f"J{i}"]).astype(float, copy=False)
        if J.ndim != 3 or J.shape[1] != 6 or J.shape[2] < 1:
            raise ProblemError(f"arms.J{i}: rows of shape {J.shape[1:]} are wrong; the rule is shape (6, N{i}) "
                               f"with N{i} >= 1")
        _rows_shape_check(f"arms.J{i}", J, n)
        out[f"J{i}"] = J
        dims.append(J.shape[2])
        for name in (f"bias{i}", f"tau_max{i}"):
            out[name] = _float_column(f"arms.{name}", arms[name], (J.shape[2],))
            _rows_shape_check(f"arms.{name}", out[name], n)
    for name in _ARM_STATES:
        if arms.get(name) is not None:
            out[name] = _float_column(f"arms.{name}", arms[name], (sum(dims),))
            _rows_shape_check(f"arms.{name}", out[name], n)
    scene = np.asarray(arms.get("scene", np.full(n, "", dtype=str))).astype(str)
    _rows_shape_check("arms.scene", scene, n)
    out["scene"] = scene
    return out


def _suspects(raw: dict, n: int) -> np.ndarray:
    """Rows that may break a rule of ``LoadProblem`` (a superset of those that do)."""
    bad = ~np.isfinite(raw["mass"]) | (raw["mass"] <= 0)
    for name in ("inertia", "r1", "r2", "accel", "omega", "alpha", "gravity", "weights"):
        bad |= _any_row(~np.isfinite(raw[name]))
    lower, upper = raw["lower"], raw["upper"]
    bad |= _any_row(np.isnan(lower) | np.isnan(upper) | (lower == np.inf) | (upper == -np.inf) | (lower > upper))
    bad |= _any_row(raw["weights"] <= 0)
    K = np.where(bad[:, None, None], np.eye(3), raw["inertia"])
    scale = np.maximum(np.abs(K).max(axis=(1, 2)), np.finfo(float).tiny)
    bad |= np.abs(K - K.transpose(0, 2, 1)).max(axis=(1, 2)) > 0.5 * _REL_TOL * scale
    moments = np.linalg.eigvalsh(K)
    a, b, c = moments[:, 0], moments[:, 1], moments[:, 2]
    bad |= (a <= 1e-12 * np.abs(moments).max(axis=1)) | (c > (a + b) * (1.0 + 0.5 * _REL_TOL))
    with np.errstate(invalid="ignore"):
        size = np.maximum(raw["mass"], np.abs(np.concatenate(
            [raw[k].reshape(n, -1) for k in ("inertia", "accel", "omega", "alpha", "gravity")], axis=1)).max(axis=1))
    bad |= ~(size < _OVERFLOW_SCALE)
    for name in _LABELS:
        if raw[name].dtype.kind != "U":
            bad[:] = True
    for key, value in raw["extra"].items():
        bad |= _any_row(np.isnan(value))
        if key == VIRTUAL_MASS_SHARE:
            if value.shape[1:] not in ((), (1,)):
                bad[:] = True
            else:
                share = value.reshape(n, -1)[:, 0] if value.ndim > 1 else value
                bad |= ~((share >= 0.0) & (share <= 1.0))
    arms = raw.get("arms")
    if arms is not None:
        for name in ("J1", "J2", "bias1", "bias2", *(k for k in _ARM_STATES if k in arms)):
            bad |= _any_row(~np.isfinite(arms[name]))
        for name in ("tau_max1", "tau_max2"):
            bad |= _any_row(np.isnan(arms[name]) | (arms[name] <= 0))
    return bad


def _freeze(raw: dict) -> dict:
    out = {}
    for key, value in raw.items():
        out[key] = _freeze(value) if isinstance(value, dict) else _frozen_column(value)
    return out


def _row(a: np.ndarray, i: int) -> np.ndarray:
    return a[i, ...]  # a view, also a 0-d one for a column of numbers


_SCALARS = ("mass", "sweep", "t")
_ROWS = tuple(name for name in _FIELD_NAMES if name not in (*_SCALARS, *_LABELS, "arms", "extra", "contacts"))


def _instance(columns: Mapping, i: int, validated: bool = True) -> LoadProblem:
    """Instance i: a view on the rows (``validated``), or a ``LoadProblem`` built and checked from them."""
    if validated and "arms" not in columns and "contacts" not in columns:
        return _rigid_view(columns, i)
    arms = None
    if "arms" in columns:
        a = columns["arms"]
        state = {k: (_row(a[k], i) if k in a else None) for k in (*_ARM_ARRAYS, *_ARM_STATES)}
        state["scene"] = str(a["scene"][i])
        arms = _view(Arms, state) if validated else Arms(**state)
    contacts = None
    if "contacts" in columns and bool(columns["contacts"]["contacts_present"][i]):
        contacts = _contacts_at(columns["contacts"], i)
    extra = {k: _row(v, i) for k, v in columns["extra"].items()}
    values = {}
    for name in _FIELD_NAMES:
        if name in ("mass", "sweep", "t"):
            values[name] = float(columns[name][i]) if validated else columns[name][i]
        elif name in _LABELS:
            values[name] = str(columns[name][i]) if validated else columns[name][i].item()
        elif name == "arms":
            values[name] = arms
        elif name == "extra":
            values[name] = ReadOnlyMapping(extra) if validated else extra
        elif name == "contacts":
            values[name] = contacts
        else:
            values[name] = _row(columns[name], i)
    return _view(LoadProblem, values) if validated else LoadProblem(**values)


def _rigid_view(columns: Mapping, i: int) -> LoadProblem:
    """``_instance(columns, i)`` of a set without arms and contacts, field by field as it makes them (the same
    fields in the same order), without its per-field dispatch: a view is made per call of a method."""
    values = dict.fromkeys(_FIELD_NAMES)
    for name in _ROWS:  # columns of two or more dimensions: a[i] is the view a[i, ...]
        values[name] = columns[name][i]
    for name in _SCALARS:
        values[name] = float(columns[name][i])
    for name in _LABELS:
        values[name] = str(columns[name][i])
    extra = columns["extra"]
    values["extra"] = ReadOnlyMapping({k: _row(v, i) for k, v in extra.items()} if extra else {})
    return _view(LoadProblem, values)


def _view(cls: type, state: dict):
    obj = object.__new__(cls)
    object.__setattr__(obj, "__dict__", state)
    return obj


def instance_view(columns: Mapping, i: int) -> LoadProblem:
    """Instance i of validated columns as a ``LoadProblem`` whose arrays are views of the rows."""
    return _instance(columns, i)


def take_columns(columns: Mapping, rows) -> dict:
    """The columns at ``rows`` (a slice: views; positions: copies over immutable buffers)."""
    out = {}
    for key, value in columns.items():
        if isinstance(value, Mapping):
            out[key] = take_columns(value, rows)
        else:
            picked = value[rows]
            out[key] = picked if isinstance(rows, slice) else _frozen_column(picked)
    return out
