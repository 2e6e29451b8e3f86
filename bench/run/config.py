"""Run configurations (TOML, read with ``tomllib``), validated into a ``RunConfig``.

A configuration file::

    description = "what this run is for"
    sets = ["default"]          # set names; "default" = every set marked default; "name[k=v]" sets options
    chunk_size = 250            # instances per piece of work (a trajectory is never split)
    time_limit_s = 10.0         # per solve and reset; longer calls are recorded with status "timeout"
    prepare_time_limit_s = 120.0  # per prepare (it may compile or build solver objects)

    [options.random]            # build options of a set (as in `ldbench list sets`)
    size = 2000

    [timing]                    # DESIGN section 6
    enabled = true
    sample = 256
    rounds = 5
    batch = true                # measure batch_ns for methods with the capability "batch"

    [invariance]                # DESIGN section 5, per method on `sample` instances of each set
    enabled = true
    sample = 8

    [limits]                    # refusals and bounds; the defaults are shown
    configurations = 1000       # configurations one method string may expand to
    instances = 100000          # instances of one set
    rounds = 1000               # timing.rounds at most
    consecutive_timeouts = 3    # then a method's remaining instances on the set are skipped (0: never)
    memory_mb = 0               # address space a worker may add per piece of work (0: no cap)

    [[matrix]]                  # methods run on every set of the run ...
    methods = ["s-inverse[c1=0.5]", "pinv"]

    [[matrix]]                  # ... or only on the sets named here
    sets = ["m-singular"]
    methods = ["s-inverse[M=instance]"]

Every error is a ``bench.ConfigError`` naming the key, the value and the rule.
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any

from ldbench import problems
from ldbench.bench import ConfigError
from ldbench.problems import ProblemError

BUILTIN = ("default", "quick")
EXECUTORS = ("serial", "process", "dask")
DEFAULT_SETS = "default"

_TOP_KEYS = {"description", "sets", "chunk_size", "time_limit_s", "prepare_time_limit_s", "executor", "jobs",
             "options", "timing", "invariance", "limits", "matrix"}
_TIMING_KEYS = {"enabled": True, "sample": 256, "rounds": 5, "batch": True}
_INVARIANCE_KEYS = {"enabled": True, "sample": 8}
_LIMIT_KEYS = {"configurations": 1000, "instances": 100_000, "rounds": 1000, "consecutive_timeouts": 3,
               "memory_mb": 0}
_SPEC = re.compile(r"^\s*([A-Za-z0-9_.\-]+)\s*(?:\[(.*)\])?\s*$")


@dataclass(frozen=True)
class SetSpec:
    name: str
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def label(self) -> str:
        if not self.options:
            return self.name
        return f"{self.name}[{','.join(f'{k}={v}' for k, v in sorted(self.options.items()))}]"


@dataclass(frozen=True)
class MatrixBlock:
    methods: tuple[str, ...]
    sets: tuple[str, ...] | None = None  # None: every set of the run


@dataclass(frozen=True)
class TimingConfig:
    enabled: bool = True
    sample: int = 256
    rounds: int = 5
    batch: bool = True


@dataclass(frozen=True)
class InvarianceConfig:
    enabled: bool = True
    sample: int = 8


@dataclass(frozen=True)
class LimitsConfig:
    """Refusals (``configurations``, ``instances``, ``rounds``) and bounds of a run (see the module docstring)."""

    configurations: int = 1000
    instances: int = 100_000
    rounds: int = 1000
    consecutive_timeouts: int = 3
    memory_mb: int = 0


@dataclass(frozen=True)
class RunConfig:
    source: str
    description: str
    sets: tuple[SetSpec, ...]
    matrix: tuple[MatrixBlock, ...]
    chunk_size: int = 250
    time_limit_s: float = 10.0
    timing: TimingConfig = TimingConfig()
    invariance: InvarianceConfig = InvarianceConfig()
    executor: str | None = None
    jobs: int | None = None
    prepare_time_limit_s: float = 120.0
    limits: LimitsConfig = LimitsConfig()

    def to_dict(self) -> dict[str, Any]:
        """The expanded configuration (what run.json records and ``--resume`` compares)."""
        return {
            "source": self.source,
            "description": self.description,
            "sets": [{"name": s.name, "options": dict(s.options)} for s in self.sets],
            "matrix": [{"sets": None if b.sets is None else list(b.sets), "methods": list(b.methods)}
                       for b in self.matrix],
            "chunk_size": self.chunk_size,
            "time_limit_s": self.time_limit_s,
            "prepare_time_limit_s": self.prepare_time_limit_s,
            "timing": vars(self.timing).copy(),
            "invariance": vars(self.invariance).copy(),
            "limits": vars(self.limits).copy(),
        }

    def methods_for(self, set_name: str) -> list[str]:
        """The method strings of every block that applies to ``set_name``, in order, without repeats."""
        out: list[str] = []
        for block in self.matrix:
            if block.sets is None or set_name in block.sets:
                out += [m for m in block.methods if m not in out]
        return out

    def with_overrides(self, sets: list[str] | None = None, methods: list[str] | None = None,
                       no_timing: bool = False, no_invariance: bool = False) -> "RunConfig":
        """The configuration with the command line's choices: ``sets`` replaces the set list (blocks keep
        their restrictions), ``methods`` replaces the matrix by one block on every set."""
        cfg = self
        if sets:
            options = {s.name: s.options for s in self.sets}
            specs = []
            for text in sets:
                name, raw = _parse_spec(text, "--sets")
                given = raw if raw else options.get(name, {})
                spec = SetSpec(name, _resolve_options(name, given, "--sets"))
                _check_size(spec, self.limits, f"--sets {text!r}")
                specs.append(spec)
            cfg = replace(cfg, sets=tuple(specs))
        if methods:
            for m in methods:
                check_method_string(m, "--methods")
            cfg = replace(cfg, matrix=(MatrixBlock(tuple(methods)),))
        if no_timing:
            cfg = replace(cfg, timing=replace(cfg.timing, enabled=False))
        if no_invariance:
            cfg = replace(cfg, invariance=replace(cfg.invariance, enabled=False))
        return cfg


def from_record(data: dict[str, Any]) -> RunConfig:
    """The configuration ``RunConfig.to_dict`` recorded (run.json's ``identity``), rebuilt as it was."""
    try:
        return RunConfig(
            source=data["source"], description=data.get("description", ""),
            sets=tuple(SetSpec(s["name"], dict(s.get("options", {}))) for s in data["sets"]),
            matrix=tuple(MatrixBlock(tuple(b["methods"]), None if b.get("sets") is None else tuple(b["sets"]))
                         for b in data["matrix"]),
            chunk_size=data["chunk_size"], time_limit_s=data["time_limit_s"],
            prepare_time_limit_s=data["prepare_time_limit_s"], timing=TimingConfig(**data["timing"]),
            invariance=InvarianceConfig(**data["invariance"]), limits=LimitsConfig(**data["limits"]))
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"the recorded configuration cannot be read ({type(exc).__name__}: {exc})") from None


# Which command-line option changes which part of the recorded configuration (to name a disagreement).
_OPTION_OF = {"sets": "--sets", "matrix": "--methods", "timing.enabled": "--no-timing",
              "invariance.enabled": "--no-invariance"}


def first_difference(given: RunConfig, recorded: RunConfig) -> str | None:
    """The command-line option (or configuration key) under which ``given`` differs from ``recorded``, with
    both values; None when they agree."""
    a, b = given.to_dict(), recorded.to_dict()
    for key in a:
        if key == "source":
            continue
        parts = [(f"{key}.{k}", a[key][k], b[key].get(k)) for k in a[key]] if isinstance(a[key], dict) else \
            [(key, a[key], b.get(key))]
        for name, mine, theirs in parts:
            if mine != theirs:
                option = _OPTION_OF.get(name, f"--config (key {name})")
                return f"{option}: {_short(mine)} here, {_short(theirs)} in the run"
    if a["source"] != b["source"]:
        return f"--config: {a['source']!r} here, {b['source']!r} in the run"
    return None


def _short(value: Any) -> str:
    if isinstance(value, list) and value and isinstance(value[0], dict) and "name" in value[0]:
        value = [SetSpec(v["name"], v.get("options", {})).label for v in value]
    elif isinstance(value, list) and value and isinstance(value[0], dict) and "methods" in value[0]:
        value = [m for v in value for m in v["methods"]]
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


# --- parsing -----------------------------------------------------------------------------------------------

def _where(source: str, key: str) -> str:
    return f"config {source}: {key}"


def check_method_string(text: Any, where: str) -> str:
    """A syntactic check of ``name[k=v,...]`` (the registry checks names and values)."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError(f"{where}: method {text!r} breaks the rule: a non-empty string name[k=v,...]")
    m = _SPEC.match(text)
    if not m or (m.group(2) is not None and not _params_ok(m.group(2))):
        raise ConfigError(f"{where}: method string {text!r} is malformed; the rule is name or name[k=v,k=a,b,...]")
    return text


def _params_ok(inner: str) -> bool:
    if not inner.strip():
        return False
    parts = re.split(r",(?=\s*[A-Za-z_][A-Za-z0-9_]*\s*=)", inner)
    return all(re.match(r"^\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*[^=\[\]]+$", p) for p in parts)


def _parse_spec(text: Any, where: str) -> tuple[str, dict[str, str]]:
    """``name`` or ``name[k=v,...]`` (no grids) into the name of a known set and its raw options."""
    if not isinstance(text, str):
        raise ConfigError(f"{where}: set {text!r} breaks the rule: a set name (string)")
    m = _SPEC.match(text)
    if not m:
        raise ConfigError(f"{where}: set {text!r} is malformed; the rule is name or name[k=v,...]")
    name, inner = m.group(1), m.group(2)
    if name not in problems.available_sets():
        raise ConfigError(f"{where}: set {name!r} is unknown; the known sets are {', '.join(problems.available_sets())}")
    options: dict[str, str] = {}
    if inner is not None:
        for part in inner.split(","):
            key, eq, value = part.partition("=")
            if not eq or not key.strip() or not value.strip():
                raise ConfigError(f"{where}: set option {part!r} of {text!r} is malformed; the rule is k=v")
            options[key.strip()] = value.strip()
    return name, options


def parse_set_spec(text: Any, where: str) -> SetSpec:
    """``name`` or ``name[k=v,...]`` into a ``SetSpec`` with every option resolved."""
    name, options = _parse_spec(text, where)
    return SetSpec(name, _resolve_options(name, options, where))


def _resolve_options(name: str, options: dict[str, Any], where: str) -> dict[str, Any]:
    try:
        return problems.sets.resolve_options(name, options)
    except ProblemError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _check_size(spec: SetSpec, limits: LimitsConfig, where: str) -> None:
    """Refuse a set larger than ``limits.instances`` before it is built."""
    try:
        count = problems.sets.set_size(spec.name, **spec.options)
    except ProblemError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if count is not None and count > limits.instances:
        opts = ", ".join(f"{k}={v!r}" for k, v in spec.options.items())
        raise ConfigError(f"{where}: set {spec.name!r} ({opts}) would have {count} instances; the limit is "
                          f"{limits.instances} (limits.instances in the run configuration)")


def _int(source: str, key: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(f"{_where(source, key)} = {value!r} breaks the rule: an integer >= {minimum}")
    return value


def _bool(source: str, key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{_where(source, key)} = {value!r} breaks the rule: true or false")
    return value


def _table(source: str, key: str, value: Any, defaults: dict[str, Any]) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{_where(source, key)} = {value!r} breaks the rule: a table")
    unknown = sorted(set(value) - set(defaults))
    if unknown:
        raise ConfigError(f"{_where(source, f'{key}.{unknown[0]}')} is unknown; accepted keys: {', '.join(defaults)}")
    return {**defaults, **value}


def from_dict(data: dict[str, Any], source: str) -> RunConfig:
    """Validate a parsed TOML document into a ``RunConfig``."""
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise ConfigError(f"{_where(source, unknown[0])} is unknown; accepted keys: {', '.join(sorted(_TOP_KEYS))}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError(f"{_where(source, 'description')} = {description!r} breaks the rule: a string")

    options = data.get("options", {})
    if not isinstance(options, dict) or not all(isinstance(v, dict) for v in options.values()):
        raise ConfigError(f"{_where(source, 'options')} breaks the rule: tables [options.SET] of set options")
    for name in options:
        if name not in problems.available_sets():
            raise ConfigError(f"{_where(source, f'options.{name}')}: set {name!r} is unknown; the known sets are "
                              f"{', '.join(problems.available_sets())}")

    raw_sets = data.get("sets", [DEFAULT_SETS])
    if isinstance(raw_sets, str):
        raw_sets = [raw_sets]
    if not isinstance(raw_sets, list) or not raw_sets:
        raise ConfigError(f"{_where(source, 'sets')} = {raw_sets!r} breaks the rule: a non-empty list of set names")
    specs: list[SetSpec] = []
    for entry in raw_sets:
        names = problems.default_sets() if entry == DEFAULT_SETS else [entry]
        for text in names:
            name, raw = _parse_spec(text, _where(source, "sets"))
            if name in {s.name for s in specs}:
                continue
            given = {**options.get(name, {}), **raw}
            specs.append(SetSpec(name, _resolve_options(name, given, _where(source, f"options.{name}"))))
    lim = _table(source, "limits", data.get("limits", {}), _LIMIT_KEYS)
    limits = LimitsConfig(_int(source, "limits.configurations", lim["configurations"], 1),
                          _int(source, "limits.instances", lim["instances"], 1),
                          _int(source, "limits.rounds", lim["rounds"], 1),
                          _int(source, "limits.consecutive_timeouts", lim["consecutive_timeouts"], 0),
                          _int(source, "limits.memory_mb", lim["memory_mb"], 0))
    for spec in specs:
        _check_size(spec, limits, _where(source, f"sets: {spec.label}"))

    matrix_raw = data.get("matrix")
    if not isinstance(matrix_raw, list) or not matrix_raw or not all(isinstance(b, dict) for b in matrix_raw):
        raise ConfigError(f"{_where(source, 'matrix')} is missing or not a list of [[matrix]] tables; the rule is at "
                          f"least one [[matrix]] block with methods = [...]")
    blocks = []
    for i, block in enumerate(matrix_raw):
        key = f"matrix[{i}]"
        unknown = sorted(set(block) - {"sets", "methods"})
        if unknown:
            raise ConfigError(f"{_where(source, f'{key}.{unknown[0]}')} is unknown; accepted keys: sets, methods")
        methods_ = block.get("methods")
        if not isinstance(methods_, list) or not methods_:
            raise ConfigError(f"{_where(source, f'{key}.methods')} = {methods_!r} breaks the rule: a non-empty list "
                              f"of method strings")
        for m in methods_:
            check_method_string(m, _where(source, f"{key}.methods"))
        sets_ = block.get("sets")
        if sets_ is not None:
            if isinstance(sets_, str):
                sets_ = [sets_]
            if not isinstance(sets_, list) or not sets_ or not all(isinstance(s, str) for s in sets_):
                raise ConfigError(f"{_where(source, f'{key}.sets')} = {sets_!r} breaks the rule: a list of set names")
            for s in sets_:
                if s not in problems.available_sets():
                    raise ConfigError(f"{_where(source, f'{key}.sets')}: set {s!r} is unknown; the known sets are "
                                      f"{', '.join(problems.available_sets())}")
            sets_ = tuple(sets_)
        blocks.append(MatrixBlock(tuple(methods_), sets_))

    chunk = _int(source, "chunk_size", data.get("chunk_size", 250), 1)
    limit = _seconds(source, "time_limit_s", data.get("time_limit_s", 10.0))
    prepare_limit = _seconds(source, "prepare_time_limit_s", data.get("prepare_time_limit_s", 120.0))
    timing = _table(source, "timing", data.get("timing", {}), _TIMING_KEYS)
    timing_cfg = TimingConfig(_bool(source, "timing.enabled", timing["enabled"]),
                              _int(source, "timing.sample", timing["sample"], 1),
                              _int(source, "timing.rounds", timing["rounds"], 1),
                              _bool(source, "timing.batch", timing["batch"]))
    if timing_cfg.rounds > limits.rounds:
        raise ConfigError(f"{_where(source, 'timing.rounds')} = {timing_cfg.rounds} breaks the rule: at most "
                          f"limits.rounds = {limits.rounds}")
    inv = _table(source, "invariance", data.get("invariance", {}), _INVARIANCE_KEYS)
    inv_cfg = InvarianceConfig(_bool(source, "invariance.enabled", inv["enabled"]),
                               _int(source, "invariance.sample", inv["sample"], 1))
    executor = data.get("executor")
    if executor is not None and executor not in EXECUTORS:
        raise ConfigError(f"{_where(source, 'executor')} = {executor!r} breaks the rule: one of {', '.join(EXECUTORS)}")
    jobs = data.get("jobs")
    if jobs is not None:
        jobs = _int(source, "jobs", jobs, 1)
    return RunConfig(source, description, tuple(specs), tuple(blocks), chunk, limit, timing_cfg, inv_cfg,
                     executor, jobs, prepare_limit, limits)


def _seconds(source: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ConfigError(f"{_where(source, key)} = {value!r} breaks the rule: a number of seconds > 0")
    return float(value)


def builtin_path(name: str):
    return resources.files("ldbench.bench") / "configs" / f"{name}.toml"


def load_config(spec: str | Path) -> RunConfig:
    """A configuration by built-in name (``default``, ``quick``) or by path to a TOML file."""
    text_spec = str(spec)
    if text_spec in BUILTIN:
        path = builtin_path(text_spec)
        source = text_spec
    else:
        path = Path(text_spec)
        source = text_spec
        if not path.is_file():
            raise ConfigError(f"--config {text_spec!r}: no such file (or built-in configuration: {', '.join(BUILTIN)})")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config {source}: not valid TOML ({exc})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config {source}: cannot be read ({exc})") from None
    return from_dict(copy.deepcopy(data), source)
