"""Named problem sets: one module per set, each declaring

``NAME`` (registry key), ``DESCRIPTION`` (one line), ``OPTIONS`` (option -> default), ``DEFAULT``
(part of the default run), ``build(**options) -> ProblemSet`` and ``count(**options) -> int`` (the number
of instances ``build`` makes, computed without building them); optionally ``build_slice(start, stop,
**options) -> ProblemSet``, instances ``start`` to ``stop - 1`` of ``build(**options)`` bit for bit,
without building the others (``get_slice`` cuts the whole set where a module has none), and with it
``stream_states(starts, **options) -> list``: for each start, a small picklable state from which
``build_slice(start, stop, **options, state=state)`` builds the piece without going over the instances
before it (a set drawn from one random stream walks the stream once for all the starts).

``available_sets()`` lists them, ``get_set(name, **options)`` builds one after checking its options,
``get_slice`` builds a piece, ``slice_recipes`` describes pieces for workers to build (``SliceRecipe``).
"""

from __future__ import annotations

import hashlib
import importlib
import json
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Mapping

import numpy as np

from ..instance import ProblemError, ProblemSet

# Built-in set modules, in the order they are listed.
_MODULES = ("beam", "random", "lift", "lever_arm", "m_singular", "share", "commanded_squeeze", "near_infeasible", "units", "dual_panda", "dual_panda_heavy", "dual_ur5", "arm_singularity",
            "palms", "palms_random", "slip", "dual_ur5_palms")


@dataclass(frozen=True)
class SetInfo:
    name: str
    description: str
    options: Mapping[str, Any]
    default: bool
    module: ModuleType


_registry: dict[str, SetInfo] | None = None


def _load() -> dict[str, SetInfo]:
    global _registry
    if _registry is None:
        reg = {}
        for mod_name in _MODULES:
            mod = importlib.import_module(f"{__name__}.{mod_name}")
            reg[mod.NAME] = SetInfo(mod.NAME, mod.DESCRIPTION, dict(mod.OPTIONS), bool(mod.DEFAULT), mod)
        _registry = reg
    return _registry


def available_sets() -> list[str]:
    """Names of every registered problem set."""
    return list(_load())


def set_info(name: str) -> SetInfo:
    reg = _load()
    if name not in reg:
        raise ProblemError(f"set: {name!r} is unknown; the known sets are {', '.join(reg)}")
    return reg[name]


def set_size(name: str, **options) -> int:
    """The number of instances of the named set with ``options``, without building it."""
    return int(set_info(name).module.count(**resolve_options(name, options)))


def default_sets() -> list[str]:
    return [n for n, info in _load().items() if info.default]


def coerce_value(value: Any, default: Any) -> Any:
    """Convert ``value`` to the type of ``default``; strings (from the CLI or TOML) are parsed.

    Raises ``ValueError`` when the value cannot be read as that type. A ``None`` default accepts anything.
    """
    kind = type(default)
    if default is None:
        return value
    if kind is bool:
        if isinstance(value, (bool, np.bool_)):
            return bool(value)
        if isinstance(value, str) and value.strip().lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.strip().lower() in ("true", "1", "yes")
        raise ValueError(f"{value!r} is not a bool")
    if kind is int:
        if isinstance(value, (bool, np.bool_)) or isinstance(value, float) and not value.is_integer():
            raise ValueError(f"{value!r} is not an int")
        try:
            return int(value)
        except (TypeError, ValueError):
            raise ValueError(f"{value!r} is not an int") from None
    if kind is float:
        if isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{value!r} is not a float")
        try:
            return float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{value!r} is not a float") from None
    if kind is str:
        if isinstance(value, str):
            return value
        raise ValueError(f"{value!r} is not a str")
    if isinstance(value, kind):
        return value
    raise ValueError(f"{value!r} is not a {kind.__name__}")


def coerce_option(owner: str, key: str, value: Any, default: Any) -> Any:
    try:
        return coerce_value(value, default)
    except ValueError as exc:
        raise ProblemError(f"{owner}: option {key}={value!r} is rejected ({exc}; default {default!r})") from None


def resolve_options(name: str, options: Mapping[str, Any]) -> dict[str, Any]:
    info = set_info(name)
    unknown = sorted(set(options) - set(info.options))
    if unknown:
        accepted = ", ".join(f"{k}={v!r}" for k, v in info.options.items()) or "none"
        raise ProblemError(f"set {name!r}: unknown option {unknown[0]!r}; accepted options: {accepted}")
    resolved = dict(info.options)
    for key, value in options.items():
        resolved[key] = coerce_option(f"set {name!r}", key, value, info.options[key])
    return resolved


def get_set(name: str, **options) -> ProblemSet:
    """Build the named set with ``options`` (unknown options or wrong types raise ``ProblemError``)."""
    info = set_info(name)
    resolved = resolve_options(name, options)
    pset = info.module.build(**resolved)
    pset.options = resolved
    pset.meta.setdefault("description", info.description)
    return pset


def _check_range(name: str, start, stop, n: int) -> None:
    if not (isinstance(start, (int, np.integer)) and isinstance(stop, (int, np.integer)) and 0 <= start <= stop <= n):
        raise ProblemError(f"set {name!r}: slice ({start!r}, {stop!r}) breaks the rule 0 <= start <= stop <= {n} "
                           f"(the number of instances), both integers")


def _slice(info: SetInfo, resolved: dict, start: int, stop: int, state: Any = None) -> ProblemSet:
    build_slice = getattr(info.module, "build_slice", None)
    if build_slice is None:
        pset = info.module.build(**resolved)[start:stop]
    elif state is None:
        pset = build_slice(start, stop, **resolved)
    else:
        pset = build_slice(start, stop, **resolved, state=state)
    pset.options = resolved
    pset.meta.setdefault("description", info.description)
    return pset


def get_slice(name: str, start: int, stop: int, **options) -> ProblemSet:
    """Instances ``start`` to ``stop - 1`` of ``get_set(name, **options)``, bit-identical to them, so that a
    worker can build its own piece of a set. A set module that can build a piece without the rest defines
    ``build_slice(start, stop, **options)``; otherwise the whole set is built and cut."""
    info = set_info(name)
    resolved = resolve_options(name, options)
    _check_range(name, start, stop, int(info.module.count(**resolved)))
    return _slice(info, resolved, int(start), int(stop))


@dataclass(frozen=True)
class SliceRecipe:
    """A piece of a named set, to be built where it is used: ``build()`` gives the same instances as
    ``get_slice(name, start, stop, **options)``, bit for bit. ``state`` is the set module's state for
    ``start`` (``stream_states``), None where it has none; with it the piece costs its own instances only.
    A recipe is a few hundred bytes pickled, for a driver to hand to a worker."""

    name: str
    start: int
    stop: int
    options: Mapping[str, Any]
    state: Any = None

    def __len__(self) -> int:
        return self.stop - self.start

    def build(self) -> ProblemSet:
        info = set_info(self.name)
        return _slice(info, resolve_options(self.name, self.options), self.start, self.stop, self.state)


def slice_recipes(name: str, bounds, **options) -> list[SliceRecipe]:
    """One ``SliceRecipe`` per ``(start, stop)`` of ``bounds``; a set module with ``stream_states`` gives
    every recipe its state, all from one pass over the set's stream (``random``: about 0.3 us per instance up
    to the last start), so that a driver describes the pieces of a large set cheaply and each worker
    builds its own in time proportional to its length."""
    info = set_info(name)
    resolved = resolve_options(name, options)
    n = int(info.module.count(**resolved))
    bounds = [tuple(b) for b in bounds]
    for start, stop in bounds:
        _check_range(name, start, stop, n)
    states = getattr(info.module, "stream_states", None)
    if states is None or getattr(info.module, "build_slice", None) is None:
        found = [None] * len(bounds)
    else:
        found = states([int(start) for start, _ in bounds], **resolved)
    return [SliceRecipe(name, int(start), int(stop), dict(resolved), state)
            for (start, stop), state in zip(bounds, found)]


def rng_for(name: str, options: Mapping[str, Any]) -> np.random.Generator:
    """The set's random generator, seeded from its name and options (same on every machine)."""
    key = json.dumps({"set": name, "options": dict(options)}, sort_keys=True, default=str)
    seed = int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little")
    return np.random.Generator(np.random.PCG64(seed))


def box_inertia(mass, dims) -> np.ndarray:
    """Inertia of a solid box about its centre, in its own axes: m/12 (b^2 + c^2, ...); for n boxes at once
    with mass (n,) and dims (n, 3), (n, 3, 3)."""
    squares = np.asarray(dims, dtype=float) ** 2
    a, b, c = squares[..., 0], squares[..., 1], squares[..., 2]
    diagonal = (np.asarray(mass, dtype=float) / 12.0)[..., None] * np.stack([b + c, a + c, a + b], axis=-1)
    out = np.zeros(diagonal.shape + (3,))
    out[..., [0, 1, 2], [0, 1, 2]] = diagonal
    return out
