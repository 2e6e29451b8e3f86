"""Sets as stacked arrays (``ProblemSet.from_arrays``): validation of all rows at once, instances made on
demand as light views on the rows, and row selection.

``validate_columns`` applies the rules of ``LoadProblem`` (DESIGN section 3) to every row at once. The
array tests are a little wider than the rules (a symmetry or triangle-inequality excess of half the
tolerance already counts), so that no row that breaks a rule can pass them through rounding; the first
row they single out is then built as a ``LoadProblem``, whose own validation decides and gives the
message, prefixed with ``instance i: ``. A row the tests single out wrongly is built, found valid and
passed over, so the set accepts exactly the rows ``LoadProblem`` accepts.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .instance import (
    _ARM_ARRAYS, _ARM_STATES, _COLUMN_FLOATS, _COLUMN_SHAPES, _CONTACT_ENTRIES, _FIELD_NAMES, _LABELS,
    _REL_TOL, VIRTUAL_MASS_SHARE, Arms, LoadProblem, ProblemError, ReadOnlyMapping, _column_defaults,
    _contacts_at, _frozen_column, _real,
)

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
    """The columns checked (module docstring) and stored over immutable buffers, defaults filled in."""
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


def _instance(columns: Mapping, i: int, validated: bool = True) -> LoadProblem:
    """Instance i: a view on the rows (``validated``), or a ``LoadProblem`` built and checked from them."""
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
