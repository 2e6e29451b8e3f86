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
    dot = f"{prefix}." if prefix else ""
    for k, v in state.items():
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
    cached properties that appeared with their true value."""
    if before == after:
        return []
    old, new = dict(before), dict(after)
    changed = [k for k in new if k not in old or old[k] != new[k]] + [f"{k} (removed)" for k in old if k not in new]
    if obj is not None:
        changed = [k for k in changed if not (k not in old and "." not in k and "[" not in k
                                              and _cached_value_ok(obj, k, new[k]))]
    return changed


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
