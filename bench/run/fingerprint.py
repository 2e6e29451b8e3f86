"""What a method changed in the instances it was handed: fingerprints of their whole state.

A method receives its own copy of every instance (unpickled for it alone) and is graded on another copy it
never had a reference to, so a change cannot reach its grade or another method. The harness still
compares each instance it handed out with its fingerprint after every call, so that a method that alters
its input (a write through ``__dict__``, a re-enabled write flag, an edited ``extra``) gets an ``error`` row
saying so instead of a graded answer to a question it rewrote.

``fingerprint(obj)`` walks the object's ``__dict__`` (recursively into nested objects such as ``arms``
and mappings such as ``extra``) and records, per field, the type and for arrays the dtype, shape and
bytes (a write flag turned on changes nothing by itself; a write through it does). It knows no field names, so new fields of ``LoadProblem`` are covered as they come.
A field that appears during a call is accepted only if it is a ``functools.cached_property`` of the
object's class whose value equals a fresh computation (``p.L`` and ``p.Y`` are computed on first use).
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cached_property
from typing import Any, Sequence

import numpy as np

_NDARRAY = np.ndarray
_FLOATS = (float, np.float64)  # by their bits: NaN (sweep, t) equals itself only that way
_PLAIN = (int, str, bool, bytes, type(None), np.int64, np.bool_)


def _token(v: Any) -> tuple:
    t = type(v)
    if t is _NDARRAY:
        return (t, v.dtype, v.shape, v.tobytes())
    if t in _FLOATS:
        return (t, v.hex())
    if t in _PLAIN:
        return (t, v)
    return (t,)


def _walk(obj: Any, prefix: str, out: list, depth: int) -> None:
    state = getattr(obj, "__dict__", None)
    if state is None and type(obj) in (tuple, list):  # e.g. the contacts: one object per arm
        for i, v in enumerate(obj):
            name = f"{prefix}[{i}]"
            token = _token(v)
            out.append((name, token))
            if len(token) == 1 and depth < 3:
                _walk(v, name, out, depth + 1)
        return
    if state is None:
        if not isinstance(obj, Mapping):
            out.append((prefix or "value", ("repr", repr(obj))))
            return
        for k, v in obj.items():
            name = f"{prefix}[{k!r}]"
            token = _token(v)
            out.append((name, token))
            if len(token) == 1 and depth < 3:  # an object of its own: look inside
                _walk(v, name, out, depth + 1)
        return
    _fields(state.items(), f"{prefix}." if prefix else "", out, depth)


def _fields(items, dot: str, out: list, depth: int) -> None:
    for k, v in items:
        t = type(v)
        if t is _NDARRAY:
            out.append((dot + k, (t, v.dtype, v.shape, v.tobytes())))
        elif t in _FLOATS:
            out.append((dot + k, (t, v.hex())))
        elif t in _PLAIN:
            out.append((dot + k, (t, v)))
        else:
            out.append((dot + k, (t,)))
            if depth < 3:
                _walk(v, dot + k, out, depth + 1)


def fingerprint(obj: Any) -> list:
    """The state of ``obj`` as a list of ``(field, token)``; two fingerprints are equal iff nothing changed."""
    out = [("__class__", (type(obj),))]
    _walk(obj, "", out, 0)
    return out


def set_fingerprint(pset: Any) -> tuple[list, list]:
    """The state of a set of instances (a ``ProblemSet``): its own fields as ``fingerprint`` records them, and
    the ``fingerprint`` of every instance of a ``problems`` sequence (as of an instance on its own), so that
    a batch call is watched as closely as the calls of one instance."""
    state = vars(pset)
    if isinstance(state.get("_columns"), dict):
        # A set kept as columns: they are its instances; the views it makes of them on demand, the caches
        # and the properties derived from the columns are not its state.
        state = {k: state[k] for k in ("name", "options", "meta", "_columns") if k in state}
    items = state.get("problems")
    each = [fingerprint(p) for p in items] if type(items) in (tuple, list) else []
    own = [("__class__", (type(pset),))]
    _fields(((k, v) for k, v in state.items() if not (each and k == "problems")), "", own, 0)
    # Instances a set keeps of its own (views of its arrays, made on demand and cached) are not its state:
    # their data is the set's arrays, which are recorded; that one was made during a call is no change.
    views = tuple(name for name, token in own if len(token) == 1 and _is_instance(token[0]))
    if views:
        own = [(name, token) for name, token in own
               if not any(name == v or name.startswith((v + ".", v + "[")) for v in views)]
    return own, each


def _is_instance(cls: type) -> bool:
    from ldbench.problems import LoadProblem

    return isinstance(cls, type) and issubclass(cls, LoadProblem)


def set_changes(before: tuple[list, list], pset: Any) -> list[str]:
    """The fields of ``pset`` (``problems[i].field`` for its instances) that differ from ``before``, a
    ``set_fingerprint`` taken before (see ``changes``)."""
    own, each = before
    own_now, each_now = set_fingerprint(pset)
    found = changes(own, own_now, pset) + _view_changes(pset)
    if each != each_now:
        if len(each) != len(each_now):
            return found + ["problems"]
        for i, (a, b) in enumerate(zip(each, each_now)):
            if a != b:
                found += [f"problems[{i}].{k}" for k in changes(a, b, pset.problems[i])]
    return found


def _view_changes(pset: Any) -> list[str]:
    """The fields of the views a set kept as columns has made (on demand, during the call or before) that
    differ from a fresh view of its columns: a view is the set's data, but a method can still write into
    the ``__dict__`` of one it was handed. The columns themselves are in ``set_fingerprint``."""
    root = getattr(pset, "_root", None)
    if getattr(pset, "_columns", None) is None or root is None:
        return []
    from ldbench.problems.instance import instance_view

    columns, views, _ = root
    found = []
    for k, view in enumerate(views):
        if view is not None:
            found += [f"problems[{k}].{f}" for f in changes(fingerprint(instance_view(columns, k)),
                                                              fingerprint(view), view)]
    return found


def _cached_value_ok(obj: Any, field: str, token: tuple) -> bool:
    """Whether the new top-level ``field`` is a cached property of ``obj``'s class holding its true value."""
    prop = type(obj).__dict__.get(field)
    if not isinstance(prop, cached_property):
        return False
    try:
        return _token(prop.func(obj)) == token
    except Exception:  # noqa: BLE001 - a property that cannot be recomputed is not accepted
        return False


def changes(before: list, after: list, obj: Any = None) -> list[str]:
    """The fields that differ between two fingerprints of ``obj`` (added, removed or changed), without the
    cached properties that appeared with their true value, nor those not computed yet in ``obj`` (``before``
    may come from an identical copy on which they were computed)."""
    if before == after:
        return []
    old, new = dict(before), dict(after)
    changed = [k for k in new if k not in old or old[k] != new[k]]
    removed = [k for k in old if k not in new]
    if obj is not None:
        changed = [k for k in changed if not (k not in old and _top_level(k) and _cached_value_ok(obj, k, new[k]))]
        removed = [k for k in removed if not (_top_level(k)
                                              and isinstance(type(obj).__dict__.get(k), cached_property))]
    return changed + [f"{k} (removed)" for k in removed]


def _top_level(name: str) -> bool:
    return "." not in name and "[" not in name


class Watch:
    """Fingerprints of instances handed to a method, taken before it saw them; ``check(k)`` names what
    changed in instance k since (an empty list if nothing did). ``prints`` may come from an identical copy
    that no method has seen (unpickled from the same bytes), so that they are taken once per piece of work."""

    def __init__(self, instances: Sequence[Any], positions: Sequence[int], prints: dict | None = None) -> None:
        self.instances = instances
        if prints is None:
            self.prints = {int(k): fingerprint(instances[int(k)]) for k in positions}
        else:
            self.prints = {int(k): prints[int(k)] for k in positions}

    def check(self, k: int) -> list[str]:
        before = self.prints.get(k)
        if before is None:
            return []
        after = fingerprint(self.instances[k])
        if after == before:
            return []
        found = changes(before, after, self.instances[k])
        if not found:  # only cached properties appeared, with their true values: expect them from now on
            self.prints[k] = after
        return found


def describe(fields: list[str], during: str) -> str:
    shown = ", ".join(fields[:6]) + (f" and {len(fields) - 6} more" if len(fields) > 6 else "")
    return (f"the method altered its input during {during} (changed: {shown}); the row is not graded, since "
            f"the answer is not to the instance as given")
