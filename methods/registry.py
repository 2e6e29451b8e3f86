"""Method discovery and configuration strings (DESIGN section 4).

Methods come from three sources, in this order:

- the built-in modules listed in ``methods.builtins.MODULES`` (each defines ``METHODS = [cls, ...]``);
- the entry-point group ``ldbench.methods`` of installed distributions; an entry point refers to a
  ``Method`` subclass, a module (its ``METHODS``, or else every ``Method`` subclass it defines) or a list
  of classes;
- plugin files given by path (``load_plugin("my_method.py")``, ``--plugin`` on the command line).

Discovery never crashes on a broken method: a module that cannot be imported, a class that breaks the
contract, or a method whose ``requires`` cannot be imported is listed as unavailable, with the reason.

A configuration string is ``name`` or ``name[key=value,...]``. Values are strings parsed to the type of the
parameter's default; ``(a,b,c)`` is a vector; several values after one key (``[solver=daqp,quadprog]``)
make a grid, which ``expand`` turns into one configured method per combination.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import inspect
import itertools
import math
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any, Iterable, Mapping

from .base import CAPABILITIES, Method, MethodError

ENTRY_POINT_GROUP = "ldbench.methods"

# A method name is a registry key and appears inside "name[k=v]" strings: no brackets, commas or '='.
NAME_RULE = re.compile(r"^[a-z0-9][a-z0-9_.+-]*$")


@dataclass(frozen=True)
class MethodEntry:
    """One discovered method. ``cls`` is None when its module could not even be imported."""

    name: str
    cls: type[Method] | None
    summary: str
    parameters: Mapping[str, Any]
    capabilities: frozenset[str]
    available: bool
    reason: str
    source: str


@dataclass(frozen=True)
class _Found:
    name: str
    cls: type[Method] | None
    source: str
    problem: str  # why it cannot be used at all ("" if it can)


_catalogue_cache: dict[str, _Found] | None = None
_plugins: dict[Path, list[_Found]] = {}
_requirement_errors: dict[str, str] = {}


# --- the contract on class attributes ------------------------------------------------------------------

def class_problems(cls: Any) -> list[str]:
    """What is wrong with ``cls`` as a method class (empty if nothing): attribute types and values."""
    if not (inspect.isclass(cls) and issubclass(cls, Method)):
        return [f"{cls!r} is not a subclass of methods.Method"]
    faults = []
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not NAME_RULE.match(name):
        faults.append(f"name {name!r} breaks the rule: lower-case letters, digits and _ . + - "
                      f"(starting with a letter or digit)")
    if not isinstance(cls.summary, str) or not cls.summary.strip():
        faults.append("summary is empty; the rule is a one-line description")
    elif "\n" in cls.summary.strip():
        faults.append("summary has several lines; the rule is one line")
    if not isinstance(cls.parameters, Mapping) or not all(isinstance(k, str) and k.isidentifier() for k in cls.parameters):
        faults.append("parameters must map identifiers to default values")
    caps = cls.capabilities
    if not isinstance(caps, (frozenset, set)):
        faults.append(f"capabilities {caps!r} is not a set")
    elif not set(caps) <= CAPABILITIES:
        unknown = ", ".join(sorted(set(caps) - CAPABILITIES))
        faults.append(f"unknown capabilities {unknown}; accepted: {', '.join(sorted(CAPABILITIES))}")
    if not isinstance(cls.requires, (tuple, list)) or not all(isinstance(r, str) for r in cls.requires):
        faults.append(f"requires {cls.requires!r} is not a tuple of import names")
    if isinstance(cls.parameters, Mapping):
        stray = sorted(set(cls.parameter_types) - set(cls.parameters))
        if stray:
            faults.append(f"parameter_types names unknown parameters {', '.join(stray)}")
    return faults


def requirement_problem(cls: type[Method]) -> str:
    """Why ``cls.requires`` cannot be imported ("" if every requirement imports)."""
    for mod_name in cls.requires:
        if mod_name not in _requirement_errors:
            try:
                importlib.import_module(mod_name)
            except Exception as exc:  # noqa: BLE001 - a broken optional dependency must not crash discovery
                _requirement_errors[mod_name] = f"requires {mod_name} ({type(exc).__name__}: {exc})"
            else:
                _requirement_errors[mod_name] = ""
        if _requirement_errors[mod_name]:
            return _requirement_errors[mod_name]
    return ""


# --- collecting classes --------------------------------------------------------------------------------

def _classes_of_module(module: ModuleType) -> list[Any]:
    if hasattr(module, "METHODS"):
        return list(module.METHODS)
    return [obj for obj in vars(module).values()
            if inspect.isclass(obj) and issubclass(obj, Method) and obj is not Method
            and obj.__module__ == module.__name__ and getattr(obj, "name", "")]


def _found_from_classes(classes: Iterable[Any], source: str) -> list[_Found]:
    found = []
    for cls in classes:
        faults = class_problems(cls)
        name = getattr(cls, "name", "") if isinstance(getattr(cls, "name", ""), str) else ""
        name = name or getattr(cls, "__qualname__", repr(cls))
        if faults:
            found.append(_Found(name, cls if inspect.isclass(cls) and issubclass(cls, Method) else None, source,
                                "breaks the method contract: " + "; ".join(faults)))
        else:
            found.append(_Found(name, cls, source, ""))
    return found


def _builtins() -> list[_Found]:
    from . import builtins

    found = []
    for mod_name in builtins.MODULES:
        source = f"builtin:methods.{mod_name}"
        try:
            module = importlib.import_module(f"{__package__}.{mod_name}")
        except Exception as exc:  # noqa: BLE001
            found.append(_Found(mod_name.replace("_", "-"), None, source,
                                f"import of methods.{mod_name} failed ({type(exc).__name__}: {exc})"))
            continue
        if not hasattr(module, "METHODS"):
            found.append(_Found(mod_name.replace("_", "-"), None, source, f"methods.{mod_name} defines no METHODS"))
            continue
        found.extend(_found_from_classes(module.METHODS, source))
    return found


def _entry_points() -> list[_Found]:
    found = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = getattr(ep, "dist", None)
        source = f"entry-point:{ep.name}={ep.value}" + (f" ({dist.name} {dist.version})" if dist else "")
        try:
            obj = ep.load()
        except Exception as exc:  # noqa: BLE001
            found.append(_Found(ep.name, None, source, f"entry point cannot be loaded ({type(exc).__name__}: {exc})"))
            continue
        if inspect.ismodule(obj):
            classes = _classes_of_module(obj)
        elif isinstance(obj, (list, tuple)):
            classes = list(obj)
        else:
            classes = [obj]
        if not classes:
            found.append(_Found(ep.name, None, source, "entry point defines no method"))
        found.extend(_found_from_classes(classes, source))
    return found


def _merge(groups: Iterable[list[_Found]]) -> dict[str, _Found]:
    out: dict[str, _Found] = {}
    for group in groups:
        for item in group:
            if item.name in out and out[item.name].source != item.source:
                warnings.warn(f"method {item.name!r} from {item.source} is ignored: the name is taken by "
                              f"{out[item.name].source}", stacklevel=3)
                continue
            out[item.name] = item
    return out


def _catalogue(refresh: bool = False) -> dict[str, _Found]:
    global _catalogue_cache
    if _catalogue_cache is None or refresh:
        _catalogue_cache = _merge([_builtins(), _entry_points()])
    return _merge([list(_catalogue_cache.values()), *_plugins.values()])


# --- plugin files --------------------------------------------------------------------------------------

def _plugin_module_name(path: Path) -> str:
    stem = re.sub(r"\W", "_", path.stem)
    digest = hashlib.sha1(str(path).encode()).hexdigest()[:10]
    return f"ldbench_plugin_{stem}_{digest}"


def load_plugin(path, *, reload: bool = False) -> list[str]:
    """Import the method file ``path`` and register its methods (its ``METHODS``, or else every ``Method``
    subclass it defines); return their names. Loading the same file again is a no-op unless ``reload``.

    The module is imported under a name derived from the file's absolute path, so that another process
    that loads the same file can unpickle its methods.
    """
    path = Path(path).expanduser().resolve()
    if path in _plugins and not reload:
        return [f.name for f in _plugins[path]]
    if not path.is_file():
        raise MethodError(f"plugin {str(path)!r}: no such file")
    if path.suffix != ".py":
        raise MethodError(f"plugin {str(path)!r}: the rule is a Python file ending in .py")
    mod_name = _plugin_module_name(path)
    spec = importlib.util.spec_from_file_location(mod_name, path)
    if spec is None or spec.loader is None:  # pragma: no cover - a .py file always has a loader
        raise MethodError(f"plugin {str(path)!r}: cannot be imported")
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        sys.modules.pop(mod_name, None)
        raise MethodError(f"plugin {str(path)!r}: import failed ({type(exc).__name__}: {exc})") from exc
    found = _found_from_classes(_classes_of_module(module), f"file:{path}")
    if not found:
        raise MethodError(f"plugin {str(path)!r}: defines no Method subclass with a name (and no METHODS list)")
    taken = {f.name: f.source for p, items in _plugins.items() if p != path for f in items}
    taken.update({name: f.source for name, f in _catalogue().items() if not f.source.startswith("file:")})
    for item in found:
        if item.name in taken:
            raise MethodError(f"plugin {str(path)!r}: method name {item.name!r} is taken by {taken[item.name]}")
    _plugins[path] = found
    return [f.name for f in found]


def unload_plugin(path) -> list[str]:
    """Forget the methods of the plugin file ``path`` (loaded by ``load_plugin``); return their names."""
    path = Path(path).expanduser().resolve()
    found = _plugins.pop(path, [])
    sys.modules.pop(_plugin_module_name(path), None)
    return [f.name for f in found]


# --- discovery -----------------------------------------------------------------------------------------

def _entry(name: str, item: _Found) -> MethodEntry:
    cls = item.cls
    reason = item.problem or (requirement_problem(cls) if cls is not None else "")
    return MethodEntry(
        name=name,
        cls=cls,
        summary=(cls.summary.strip() if cls is not None and isinstance(cls.summary, str) else ""),
        parameters=dict(cls.parameters) if cls is not None and isinstance(cls.parameters, Mapping) else {},
        capabilities=frozenset(cls.capabilities) if cls is not None and not item.problem else frozenset(),
        available=not reason,
        reason=reason,
        source=item.source,
    )


def discover(plugins: Iterable[str | Path] = (), *, refresh: bool = False) -> dict[str, MethodEntry]:
    """Every known method, by name: built-ins, entry points, and the plugin files loaded so far plus
    ``plugins``. ``refresh`` rescans the built-ins and entry points (for example after an install)."""
    for path in plugins:
        load_plugin(path)
    return {name: _entry(name, item) for name, item in _catalogue(refresh).items()}


def known_names() -> dict[str, str]:
    """Every registered name and its source, without importing the methods' optional dependencies."""
    return {name: item.source for name, item in _catalogue().items()}


def entry(name: str) -> MethodEntry:
    """The entry of one method (available or not); ``MethodError`` listing the known names if unknown."""
    catalogue = _catalogue()
    if name not in catalogue:
        catalogue = _catalogue(refresh=True)  # installed since the last scan?
    if name not in catalogue:
        known = ", ".join(sorted(catalogue)) or "none"
        raise MethodError(f"method {name!r} is unknown; the known methods are: {known}")
    return _entry(name, catalogue[name])


def available() -> list[str]:
    """Names of every discovered method that can be used here."""
    return [name for name, e in discover().items() if e.available]


def method_class(name: str) -> type[Method]:
    """The class registered as ``name``; ``MethodError`` if it is unknown or unavailable (with the reason)."""
    e = entry(name)
    if not e.available:
        raise MethodError(f"method {name!r} ({e.source}) is unavailable: {e.reason}")
    return e.cls  # type: ignore[return-value]


# --- configuration strings -----------------------------------------------------------------------------

def _split_top_level(text: str, spec: str) -> list[str]:
    parts, depth, current = [], 0, []
    for ch in text:
        if ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
            if depth < 0:
                raise MethodError(f"method {spec!r}: unbalanced {ch!r}")
        if ch == "," and depth == 0:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    if depth:
        raise MethodError(f"method {spec!r}: unbalanced brackets")
    parts.append("".join(current))
    return [p.strip() for p in parts]


def _value(token: str, spec: str) -> Any:
    token = token.strip()
    if not token:
        raise MethodError(f"method {spec!r}: empty value; the rule is name[key=value,...]")
    if len(token) >= 2 and token[0] == token[-1] and token[0] in "'\"":
        return token[1:-1]
    if token[0] == "(":
        if token[-1] != ")":
            raise MethodError(f"method {spec!r}: vector {token!r} does not end with ')'")
        return [_value(t, spec) for t in _split_top_level(token[1:-1], spec) if t]
    return token


def parse(spec: str) -> tuple[str, dict[str, list[Any]]]:
    """Split ``"name[k=a,b,j=c]"`` into ``("name", {"k": ["a", "b"], "j": ["c"]})`` (values unparsed)."""
    if not isinstance(spec, str):
        raise MethodError(f"method {spec!r}: the rule is a string name[key=value,...]")
    text = spec.strip()
    if "[" not in text:
        if "]" in text:
            raise MethodError(f"method {spec!r}: ']' without '['")
        return text, {}
    name, _, rest = text.partition("[")
    if not rest.endswith("]"):
        raise MethodError(f"method {spec!r}: the parameters must end with ']'; the rule is name[key=value,...]")
    params: dict[str, list[Any]] = {}
    key = None
    body = rest[:-1]
    for token in _split_top_level(body, spec) if body.strip() else []:
        head, eq, tail = token.partition("=")
        if eq and head.strip().isidentifier():
            key = head.strip()
            if key in params:
                raise MethodError(f"method {spec!r}: parameter {key!r} is given twice")
            params[key] = [_value(tail, spec)]
        elif key is None:
            raise MethodError(f"method {spec!r}: {token!r} is not key=value; the rule is name[key=value,...]")
        else:
            params[key].append(_value(token, spec))  # another grid value of the previous key
    return name.strip(), params


# A method string may expand to at most this many configurations (a run configuration's
# ``limits.configurations`` overrides it); a larger grid is refused before anything is built.
MAX_CONFIGURATIONS = 1000


def configuration_count(spec: str) -> int:
    """How many configurations the grid ``spec`` expands to (the product of its value lists' lengths)."""
    _, grid = parse(spec)
    return math.prod(len(values) for values in grid.values())


def _grid(spec: str, params: Mapping[str, Any], max_configurations: int | None):
    name, grid = parse(spec)
    cls = method_class(name)
    clash = sorted(set(grid) & set(params))
    if clash:
        raise MethodError(f"method {spec!r}: parameter {clash[0]!r} is given both in the string and as a keyword")
    count = math.prod(len(values) for values in grid.values())
    if max_configurations is not None and count > max_configurations:
        sizes = " x ".join(f"{len(v)} {k}" for k, v in grid.items() if len(v) > 1)
        raise MethodError(f"method {spec!r} expands to {count} configurations ({sizes}); the limit is "
                          f"{max_configurations} (limits.configurations in a run configuration)")
    return cls, list(grid), [grid[k] for k in grid], count


def expand(spec: str, /, *, max_configurations: int | None = MAX_CONFIGURATIONS, **params: Any) -> list[Method]:
    """Every configuration of the grid ``spec`` (one per combination of the listed values), in order. A grid
    of more than ``max_configurations`` (None: no limit) is refused with ``MethodError``."""
    cls, keys, values, _ = _grid(spec, params, max_configurations)
    return [cls(**dict(zip(keys, combo)), **params) for combo in itertools.product(*values)]


def configuration(spec: str, index: int, **params: Any) -> Method:
    """The ``index``-th configuration of ``expand(spec)`` (the same order), built alone."""
    cls, keys, values, count = _grid(spec, params, None)
    if not 0 <= index < count:
        raise MethodError(f"method {spec!r}: configuration {index} does not exist (the grid has {count})")
    combo = []
    for options in reversed(values):  # itertools.product varies the last key fastest
        index, k = divmod(index, len(options))
        combo.append(options[k])
    return cls(**dict(zip(keys, reversed(combo))), **params)


def get(spec: str, **params: Any) -> Method:
    """One configured method: ``get("s-inverse[c1=0.7]")`` or ``get("s-inverse", c1=0.7)``."""
    configs = expand(spec, **params)
    if len(configs) != 1:
        raise MethodError(f"method {spec!r} is a grid of {len(configs)} configurations; use methods.expand")
    return configs[0]
