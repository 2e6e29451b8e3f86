"""The comparison report of one run (DESIGN section 8): ``report.md``, ``report.html`` and ``figures/``.

``write_report(run_dir, out_dir=None)`` reads a results directory and writes the report into ``out_dir``
(default: the results directory). Every section fills itself from whatever the run contains and is left
out when the run has no data for it. The Markdown file links the figures (SVG, plus PNG for quick
viewing); the HTML file is one self-contained page with the SVG inlined (no network, readable offline).
Tables keep one row per method configuration, sorted by method key, so that two reports diff line by line.
"""

from __future__ import annotations

import html
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from . import ConfigError, __version__
from . import figures as figs
from . import profiles

RESIDUAL_LIMIT = 1e-6     # an answer with a larger relative residual misses L f = Y (DESIGN section 5)
JUMP_FACTOR = 10.0        # breakdown: the answer changes by more than this factor from one sweep value to the next
GAP_TIE = 1e-9            # accuracy profile: relative cost gaps below this count as ties (solver tolerance)
RESIDUAL_FLOOR = 1e-17    # exact zeros drawn at this value on log axes
MIN_PROFILE_INSTANCES = 10
MAX_TRAJECTORIES = 3      # per set, in the order the set lists them

FORCE_COLS = [f"f{j}" for j in (0, 1, 2, 6, 7, 8)]
TORQUE_COLS = [f"f{j}" for j in (3, 4, 5, 9, 10, 11)]


# =====================================================================================================
# The run's data

TIMING_SAMPLES_FILE = "timing_samples.parquet"  # optional: set, method_key, instance, round, solve_ns


@dataclass
class RunData:
    """One results directory: ``meta`` (run.json), ``solutions`` (one row per instance x method
    configuration), ``timings`` (per set x method), ``invariance`` (per set x method x check) and, where the
    run recorded them, ``timing_samples`` (per timed instance and round)."""

    directory: Path
    meta: dict
    solutions: pd.DataFrame
    timings: pd.DataFrame | None = None
    invariance: pd.DataFrame | None = None
    timing_samples: pd.DataFrame | None = None
    _set_meta: dict = field(default_factory=dict, repr=False)
    _sets: dict = field(default_factory=dict, repr=False)

    @property
    def run_id(self) -> str:
        return str(self.meta.get("run_id") or self.directory.name)

    @property
    def method_keys(self) -> list[str]:
        return sorted(self.solutions["method_key"].unique())

    @property
    def sets(self) -> list[str]:
        """Set names in the order of the run's configuration (then any others, sorted)."""
        present = list(dict.fromkeys(self.solutions["set"]))
        order = [s for s in _configured_sets(self.meta) if s in present]
        return order + sorted(s for s in present if s not in order)

    def set_options(self, name: str) -> dict:
        entry = (self.meta.get("sets") or {}).get(name)
        return dict(entry.get("options", {})) if isinstance(entry, dict) else {}

    def set_meta(self, name: str) -> dict:
        """The set's metadata (sweep label and scale, description): from run.json if recorded there, else
        from the set rebuilt with the run's options; empty when the set is not known to this installation."""
        if name not in self._set_meta:
            entry = (self.meta.get("sets") or {}).get(name)
            meta = dict(entry.get("meta", {})) if isinstance(entry, dict) else {}
            if not meta:
                pset = self.problem_set(name)
                meta = dict(pset.meta) if pset is not None else {}
            self._set_meta[name] = meta
        return self._set_meta[name]

    def problem_set(self, name: str):
        """The set rebuilt with the run's options (sets are deterministic), or None if it cannot be built."""
        if name not in self._sets:
            import problems
            try:
                self._sets[name] = problems.get_set(name, **self.set_options(name))
            except Exception:  # noqa: BLE001 - a set from a plugin or an older version
                self._sets[name] = None
        return self._sets[name]

    def method_info(self, key: str) -> dict:
        """The run's record of a method configuration (settings, solver versions, capabilities)."""
        for record in self.meta.get("plan", []) or []:
            if record.get("key") == key:
                return record
        methods = self.meta.get("methods")
        if isinstance(methods, dict) and isinstance(methods.get(key), dict):
            return methods[key]
        return {}


def _configured_sets(meta: dict) -> list[str]:
    config = meta.get("config", {})
    sets = config.get("sets", []) if isinstance(config, dict) else []
    names = [s["name"] if isinstance(s, dict) else str(s) for s in sets] if isinstance(sets, list) else []
    if not names and isinstance(meta.get("sets"), dict):
        names = list(meta["sets"])
    return names


def load_run(run_dir) -> RunData:
    """Read a results directory written by ``ldbench run`` (``bench.results.load``); raise ``ConfigError``
    naming the directory when it is not one or holds no solutions."""
    from . import results

    directory = Path(run_dir)
    if not (directory / results.SOLUTIONS_FILE).is_file() and not (directory / results.CHUNKS_DIR).is_dir():
        if not directory.is_dir():
            raise ConfigError(f"results: {str(directory)!r} is not a directory")
        raise ConfigError(f"results: {str(directory)!r} has no {results.SOLUTIONS_FILE}; the rule is a "
                          f"directory written by `ldbench run`")
    res = results.load(directory)
    if res.solutions.empty:
        raise ConfigError(f"results: {str(directory)!r} has no solution rows; nothing to report")
    samples_path = directory / TIMING_SAMPLES_FILE
    samples = pd.read_parquet(samples_path) if samples_path.is_file() else None
    return RunData(directory, res.run, res.solutions, res.timings, res.invariance, samples)


# =====================================================================================================
# The document: blocks shared by the Markdown and the HTML renderer

@dataclass
class Para:
    text: str  # inline `code` and **bold** are rendered in both formats


@dataclass
class Bullets:
    items: list[str]


@dataclass
class Heading:
    text: str


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    numeric: list[bool] | None = None  # right-align these columns


@dataclass
class Fig:
    saved: figs.SavedFigure
    caption: str


@dataclass
class Section:
    anchor: str
    title: str
    blocks: list = field(default_factory=list)


def fmt(x, digits: int = 3) -> str:
    """A number for a table: 3 significant digits, plain between 1e-3 and 1e5, else scientific; NaN is '–'."""
    if x is None:
        return "–"
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    if v == 0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e5:
        decimals = max(0, digits - 1 - int(math.floor(math.log10(a))))
        return f"{v:.{decimals}f}"
    return f"{v:.{digits - 1}e}"


def sweep_value(x) -> str:
    """A sweep value with the digits that tell it from close neighbours (1.000001 is not 1)."""
    return "–" if x is None or math.isnan(float(x)) else f"{float(x):.7g}"


def num(x: float) -> str:
    """A constant for prose: ``1e-6``, ``10``, ``0.5``."""
    text = f"{x:g}"
    return re.sub(r"e([+-])0*(\d)", lambda m: "e" + ("-" if m.group(1) == "-" else "") + m.group(2), text)


def pct(x) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100.0 * float(x):.1f}"


def code(s: str) -> str:
    return f"`{s}`"


# =====================================================================================================
# Computations of the sections (plain data, tested on their own)

def _finite(values) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    return v[np.isfinite(v)]


def _median(values) -> float:
    v = _finite(values)
    return float(np.median(v)) if v.size else float("nan")


def _max(values) -> float:
    v = _finite(values)
    return float(v.max()) if v.size else float("nan")


def _p95(values) -> float:
    v = _finite(values)
    return float(np.percentile(v, 95)) if v.size else float("nan")


def _bool_share(values) -> float:
    v = np.asarray(values)
    return float(v.astype(bool).mean()) if v.size else float("nan")


@dataclass
class InstanceTimes:
    """(instances x methods) solve times in µs of one set. ``measured`` is False when the run recorded only
    each method's median over the timed instances: every instance is then charged that median."""

    times: pd.DataFrame
    measured: bool


def instance_times(rows: pd.DataFrame, samples: pd.DataFrame | None = None) -> InstanceTimes | None:
    """The per-instance solve times of one set's rows: from the timing samples (median over rounds) where the
    run recorded them, else from a per-instance ``solve_us`` column, else the method's median."""
    keys = sorted(rows["method_key"].unique())
    if samples is not None and not samples.empty and len(rows):
        s = samples[(samples["set"] == rows["set"].iloc[0]) & samples["method_key"].isin(keys)]
        if not s.empty:
            per = s.groupby(["instance", "method_key"])["solve_ns"].median().unstack("method_key") / 1e3
            return InstanceTimes(per.reindex(columns=keys), True)
    if "solve_us" not in rows or not rows["solve_us"].notna().any():
        return None
    times = rows.pivot_table(index="instance", columns="method_key", values="solve_us", aggfunc="first", dropna=False)
    varies = rows.groupby("method_key")["solve_us"].nunique().max() > 1
    return InstanceTimes(times.reindex(columns=keys), bool(varies))


def _failures(rows: pd.DataFrame) -> pd.DataFrame:
    """(instances x methods) True where the answer is not honest (DESIGN section 5)."""
    honest = rows.pivot_table(index="instance", columns="method_key", values="honest", aggfunc="first")
    return ~honest.fillna(False).astype(bool)


@dataclass
class TimeSummary:
    sgm_us: pd.Series            # shifted geometric mean per method (µs), failures charged
    relative: pd.Series          # sgm / the smallest sgm
    charge_us: float             # the time a failure was charged
    instances: int               # instances in the mean
    measured: bool               # per-instance times (else each method's median stands for every instance)


def time_summary(rows: pd.DataFrame, samples: pd.DataFrame | None = None) -> TimeSummary | None:
    """Shifted geometric mean of the per-instance solve time per method over the instances timed for every
    method, each failure charged ``FAILURE_PENALTY`` x the slowest successful solve on the set."""
    it = instance_times(rows, samples)
    if it is None:
        return None
    times = it.times.dropna(how="all")
    complete = times.notna().all(axis=1)
    times = times[complete] if complete.any() else times
    if times.empty:
        return None
    failed = _failures(rows).reindex(index=times.index, columns=times.columns).fillna(True)
    charged, charge = profiles.charge_failures(times.to_numpy(), failed.to_numpy())
    sgm = pd.Series([profiles.shifted_geometric_mean(charged[:, j], profiles.TIME_SHIFT_US)
                     for j in range(charged.shape[1])], index=times.columns)
    best = sgm[np.isfinite(sgm)].min() if np.isfinite(sgm).any() else float("nan")
    return TimeSummary(sgm, sgm / best, charge, len(times), it.measured)


def set_summary(rows: pd.DataFrame, timings: pd.DataFrame | None, samples: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per method configuration of one set: the columns of the summary table (fractions 0..1)."""
    out = []
    ts = time_summary(rows, samples)
    tim = None
    if timings is not None and not timings.empty:
        tim = timings.set_index("method_key")
    for key, g in rows.groupby("method_key", sort=True):
        ok = g["status"].eq("solved")
        r = {
            "method_key": key,
            "instances": len(g),
            "success": _bool_share(ok),
            "within_limits": _bool_share(g["within_limits"]),
            "honest": _bool_share(g["honest"]),
            "residual_median": _median(g["residual"]),
            "residual_max": _max(g["residual"]),
            "internal_force_median": _median(g["internal_force"]),
            "internal_torque_median": _median(g["internal_torque"]),
            "share1_median": _median(g["share1"]),
            "ref_gap_median": _median(g["ref_gap"]),
            "ref_gap_p95": _p95(g["ref_gap"]),
        }
        for col in ("solve_us", "solve_us_p95", "batch_ns"):
            value = float("nan")
            if tim is not None and key in tim.index and col in tim.columns:
                value = float(tim.loc[key, col])
            elif col in g and col == "solve_us":
                value = _median(g[col])
            elif col in g and col == "solve_us_p95":
                value = _p95(g["solve_us"]) if "solve_us" in g else float("nan")
            r[col] = value
        r["sgm_relative"] = float(ts.relative.get(key, np.nan)) if ts is not None else float("nan")
        out.append(r)
    return pd.DataFrame(out).set_index("method_key")


@dataclass
class ProfileData:
    keys: list[str]
    ratios: np.ndarray      # (instances, methods), inf for failures
    instances: int
    measured: bool = True   # False: time profile from each method's median (no per-instance times)


def time_profile(rows: pd.DataFrame, samples: pd.DataFrame | None = None) -> ProfileData | None:
    """Performance ratios of the per-instance solve time; a dishonest answer is infinitely slow."""
    it = instance_times(rows, samples)
    if it is None:
        return None
    times = it.times.dropna(how="all")
    if len(times) < MIN_PROFILE_INSTANCES:
        return None
    failed = _failures(rows).reindex(index=times.index, columns=times.columns).fillna(True)
    cost = np.array(times.to_numpy(dtype=float))
    cost[failed.to_numpy()] = np.inf
    cost = np.maximum(cost, 1e-3)  # a 1 ns floor keeps a ratio finite for a clock that read 0
    return ProfileData(list(times.columns), profiles.performance_ratios(cost), len(times), it.measured)


def accuracy_profile(rows: pd.DataFrame) -> ProfileData | None:
    """Performance ratios of |ref_gap| (ties below ``GAP_TIE``) on the instances with a reference optimum.

    An answer counts as a failure when its status is not ``solved``, its residual exceeds the limit, it
    breaks a limit of the instance, or it has no ref_gap.
    """
    if "ref_gap" not in rows:
        return None
    gap = rows.pivot_table(index="instance", columns="method_key", values="ref_gap", aggfunc="first", dropna=False)
    gap = gap.dropna(how="all")
    if len(gap) < MIN_PROFILE_INSTANCES:
        return None
    idx = rows.set_index(["instance", "method_key"])
    good = (idx["status"].eq("solved") & idx["within_limits"].astype(bool) & (idx["residual"] <= RESIDUAL_LIMIT))
    good = good.unstack("method_key").reindex(index=gap.index, columns=gap.columns).fillna(False).astype(bool)
    cost = np.maximum(np.abs(np.array(gap.to_numpy(dtype=float))), GAP_TIE)
    cost[~good.to_numpy() | ~np.isfinite(gap.to_numpy(dtype=float))] = np.inf
    return ProfileData(list(gap.columns), profiles.performance_ratios(cost), len(gap))


def _force_norms(g: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Largest force component (N) and largest torque component (N·m) of each answer."""
    f = np.abs(g[FORCE_COLS].to_numpy(dtype=float)).max(axis=1)
    n = np.abs(g[TORQUE_COLS].to_numpy(dtype=float)).max(axis=1)
    return f, n


def sweep_order(rows: pd.DataFrame) -> np.ndarray:
    """The distinct sweep values in the order the set lists its instances."""
    ordered = rows.sort_values("instance")["sweep"].to_numpy(dtype=float)
    ordered = ordered[np.isfinite(ordered)]
    return np.asarray(list(dict.fromkeys(ordered.tolist())))


def sweep_curves(rows: pd.DataFrame, key: str) -> pd.DataFrame:
    """Per sweep value (set order) for one method, over its answers with status ``solved``: the worst
    residual and the largest force / torque component (NaN where none is solved); over every instance: the
    share solved, the share within limits, and ``bad_status``, the first status that is neither ``solved``
    nor honest (an ``infeasible`` the reference confirms is honest), "" if there is none."""
    g = rows[rows["method_key"] == key]
    order = sweep_order(rows)
    force, torque = _force_norms(g)
    solved = g["status"].eq("solved").to_numpy()
    g = g.assign(_force=np.where(solved, force, np.nan), _torque=np.where(solved, torque, np.nan),
                 _residual=np.where(solved, g["residual"], np.nan), _solved=solved,
                 _bad=np.where(~solved & ~g["honest"].astype(bool).to_numpy(), g["status"], ""))
    by = g.groupby("sweep", sort=False)
    frame = pd.DataFrame({
        "residual": by["_residual"].max(),
        "force": by["_force"].max(),
        "torque": by["_torque"].max(),
        "solved": by["_solved"].mean(),
        "within_limits": by["within_limits"].mean(),
        "ref_gap": by["ref_gap"].median(),
        "bad_status": by["_bad"].agg(lambda s: next((v for v in s if v), "")),
    })
    return frame.reindex(order)


@dataclass
class Breakdown:
    value: float | None  # the first sweep value that breaks the method, None if none does
    reason: str          # with the numbers
    kind: str = ""       # the rule that fired, without numbers (to group methods in the notes)


JUMP_FLOOR = 1e-6  # N or N·m: below this (or 1e-9 of the curve's largest value) a change is round-off, not a jump


def breakdown_point(curve: pd.DataFrame) -> Breakdown:
    """The first sweep value (set order) where a status is neither ``solved`` nor honest (an ``infeasible``
    that the reference confirms is honest), the worst residual of the solved answers exceeds
    ``RESIDUAL_LIMIT``, or the largest force or torque component changes by more than ``JUMP_FACTOR`` from
    the previous sweep value with a solved answer."""
    floors = {part: max(JUMP_FLOOR, 1e-9 * (_max(curve[part]) if curve[part].notna().any() else 0.0))
              for part in ("force", "torque")}
    prev: dict[str, float] | None = None
    for value, row in curve.iterrows():
        if row["bad_status"]:
            return Breakdown(float(value), f"status {row['bad_status']}", f"status {row['bad_status']}")
        if math.isnan(row["residual"]):
            continue  # no solved answer, and every other one is an honest infeasible verdict
        if row["residual"] > RESIDUAL_LIMIT:
            return Breakdown(float(value), f"residual {fmt(row['residual'])} > {num(RESIDUAL_LIMIT)}",
                             f"residual above {num(RESIDUAL_LIMIT)}")
        now = {part: max(float(row[part]), floors[part]) for part in floors}
        if prev is not None:
            for part, unit in (("force", "N"), ("torque", "N·m")):
                a, b = prev[part], now[part]
                if max(a, b) / min(a, b) > JUMP_FACTOR:
                    return Breakdown(float(value), f"largest {part} jumps {fmt(a)} -> {fmt(b)} {unit}",
                                     f"largest {part} jumps more than {num(JUMP_FACTOR)}x")
        prev = now
    return Breakdown(None, "none in the swept range")


def trajectory_rates(g: pd.DataFrame) -> dict[str, float]:
    """Largest force and torque rates (N/s, N·m/s) along one trajectory of one method (rows in time order):
    the largest 2-norm change of an arm's force or wrist torque per second between consecutive samples."""
    t = g["t"].to_numpy(dtype=float)
    f = g[[f"f{j}" for j in range(12)]].to_numpy(dtype=float)
    out = {"force_rate": float("nan"), "torque_rate": float("nan")}
    if len(t) < 2:
        return out
    dt = np.diff(t)
    dt[dt <= 0] = np.nan
    df = np.diff(f, axis=0)
    force = np.maximum(np.linalg.norm(df[:, 0:3], axis=1), np.linalg.norm(df[:, 6:9], axis=1)) / dt
    torque = np.maximum(np.linalg.norm(df[:, 3:6], axis=1), np.linalg.norm(df[:, 9:12], axis=1)) / dt
    out["force_rate"] = _max(force)
    out["torque_rate"] = _max(torque)
    return out


def share_sets(run: RunData) -> list[str]:
    """Sets on which the S-inverse ran with the instance's own c1 (the load-sharing sweep)."""
    out = []
    for name in run.sets:
        keys = run.solutions.loc[run.solutions["set"] == name, "method_key"].unique()
        if any("c1=instance" in k for k in keys) and run.solutions.loc[run.solutions["set"] == name, "sweep"].notna().any():
            out.append(name)
    return out


def swept_sets(run: RunData) -> list[str]:
    shared = set(share_sets(run))
    out = []
    for name in run.sets:
        rows = run.solutions[run.solutions["set"] == name]
        if name not in shared and len(sweep_order(rows)) >= 3:
            out.append(name)
    return out


def trajectory_sets(run: RunData) -> list[str]:
    return [name for name in run.sets if run.solutions.loc[run.solutions["set"] == name, "t"].notna().any()]


# =====================================================================================================
# Sections

@dataclass
class Context:
    run: RunData
    palette: figs.Palette
    figure_dir: Path
    summaries: dict[str, pd.DataFrame] = field(default_factory=dict)
    breakdowns: dict[str, dict[str, Breakdown]] = field(default_factory=dict)
    rates: dict[str, pd.DataFrame] = field(default_factory=dict)

    def rows(self, set_name: str) -> pd.DataFrame:
        s = self.run.solutions
        return s[s["set"] == set_name]

    def timings(self, set_name: str) -> pd.DataFrame | None:
        t = self.run.timings
        if t is None or "set" not in t:
            return None
        return t[t["set"] == set_name]

    def figure(self, fig, name: str, caption: str) -> Fig:
        return Fig(figs.save(fig, self.figure_dir, _slug(name)), caption)

    def summary(self, set_name: str) -> pd.DataFrame:
        if set_name not in self.summaries:
            self.summaries[set_name] = set_summary(self.rows(set_name), self.timings(set_name), self.run.timing_samples)
        return self.summaries[set_name]


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def _flatten(d: Any, prefix: str = "") -> list[tuple[str, str]]:
    """Nested dicts as (dotted key, text) pairs."""
    if isinstance(d, dict):
        out: list[tuple[str, str]] = []
        for k, v in d.items():
            out.extend(_flatten(v, f"{prefix}{k}."))
        return out
    label = prefix[:-1] if prefix.endswith(".") else prefix
    if isinstance(d, (list, tuple)):
        return [(label, ", ".join(str(x) for x in d))]
    return [(label, str(d))]


def _blas_text(blas: Any) -> str:
    try:
        info = blas["numpy"]["blas"]
        text = f"{info.get('name', '?')} {info.get('version', '')}".strip()
        config = info.get("openblas configuration")
        return f"{text} ({config})" if config else text
    except (KeyError, TypeError):
        return "–"


def section_provenance(ctx: Context) -> Section | None:
    run = ctx.run
    meta = run.meta
    prov = meta.get("provenance", {}) if isinstance(meta.get("provenance"), dict) else {}
    config = meta.get("config", {}) if isinstance(meta.get("config"), dict) else {}
    git = prov.get("git", {}) if isinstance(prov.get("git"), dict) else {}
    rows: list[list[str]] = []
    add = lambda item, value: rows.append([item, str(value)]) if value not in (None, "", {}) else None
    commit = git.get("commit")
    if commit:
        add("commit", f"{commit}" + (" (with uncommitted changes)" if git.get("dirty") else ""))
    add("configuration", f"{config.get('source', '')}: {config.get('description', '')}".strip(": "))
    add("state", meta.get("state"))
    add("started", meta.get("created"))
    add("finished", meta.get("finished"))
    if prov.get("cpu"):
        add("machine", f"{prov['cpu']}, {prov.get('cpu_count', '?')} logical CPUs; {prov.get('platform', '')}")
    add("Python", f"{prov.get('python', '')} ({prov.get('implementation', '')})" if prov.get("python") else None)
    add("ldbench", prov.get("ldbench"))
    if prov.get("blas"):
        add("BLAS", _blas_text(prov["blas"]))
    timing = config.get("timing", {})
    if isinstance(timing, dict) and timing:
        text = f"sample {timing.get('sample')} instances per set, {timing.get('rounds')} rounds" if timing.get("enabled", True) else "off"
        if run.timings is not None and "timer_ns" in run.timings and run.timings["timer_ns"].notna().any():
            text += f"; clock overhead {fmt(_median(run.timings['timer_ns']))} ns (not subtracted)"
        add("timing", text)
    durations = meta.get("durations")
    if isinstance(durations, dict) and durations:
        add("durations (s)", ", ".join(f"{k.removesuffix('_s')} {fmt(v)}" for k, v in durations.items()))
    blocks: list = []
    if rows:
        blocks.append(Table(["item", "value"], rows))
    packages = prov.get("packages")
    if isinstance(packages, dict) and packages:
        blocks.append(Heading("Library versions"))
        blocks.append(Table(["package", "version"], [[code(k), str(v)] for k, v in packages.items()]))
    table = []
    for key in run.method_keys:
        info = run.method_info(key)
        settings = info.get("settings", {})
        versions = info.get("solver_versions", {})
        set_text = "; ".join(f"{k}={v}" for k, v in _flatten(settings)) if isinstance(settings, dict) and settings else (str(settings) if settings else "–")
        ver_text = ", ".join(f"{k} {v}" for k, v in versions.items()) if isinstance(versions, dict) and versions else "–"
        caps = ", ".join(info.get("capabilities", [])) or "–"
        table.append([code(key), caps, ver_text, set_text])
    blocks.append(Heading("Method configurations and the settings they ran with"))
    blocks.append(Table(["method", "capabilities", "solver versions", "settings"], table))
    set_rows = []
    for name in run.sets:
        options = run.set_options(name)
        opts = ", ".join(f"{k}={v}" for k, v in options.items()) if options else "–"
        set_rows.append([code(name), str(ctx.rows(name)["instance"].nunique()), opts, _set_description(name)])
    blocks.append(Heading("Problem sets"))
    blocks.append(Table(["set", "instances", "options", "description"], set_rows, [False, True, False, False]))
    notes = meta.get("notes")
    if isinstance(notes, list) and notes:
        blocks.append(Heading("Notes of the run"))
        blocks.append(Bullets([str(n) for n in notes]))
    return Section("provenance", "Provenance", blocks)


def _set_description(name: str) -> str:
    import problems
    try:
        return problems.set_info(name).description
    except Exception:  # noqa: BLE001 - a set this installation does not know
        return "–"


SUMMARY_COLUMNS = [
    ("success", "solved %", pct),
    ("within_limits", "within limits %", pct),
    ("honest", "honest %", pct),
    ("residual_median", "residual median", fmt),
    ("residual_max", "residual max", fmt),
    ("internal_force_median", "internal force median (N)", fmt),
    ("internal_torque_median", "internal torque median (N·m)", fmt),
    ("share1_median", "share1 median", fmt),
    ("ref_gap_median", "ref_gap median", fmt),
    ("ref_gap_p95", "ref_gap p95", fmt),
    ("solve_us", "solve median (µs)", fmt),
    ("solve_us_p95", "solve p95 (µs)", fmt),
    ("batch_ns", "batch (ns/instance)", fmt),
    ("sgm_relative", "time SGM (x fastest)", fmt),
]


def section_summary(ctx: Context) -> Section | None:
    blocks: list = [Para(
        "One row per method configuration. **solved %**: status `solved`; **within limits %**: the answer "
        "meets every force, wrist-torque and joint-torque limit of the instance; **honest %**: the status agrees "
        "with the facts (`solved` with residual <= 1e-6, and within the limits the method claims to honour, or "
        "`infeasible` where the reference proves infeasibility); **residual**: relative error of `L f = Y`; "
        "**internal force/torque**: norms of the virtual-stick internal wrench; **share1**: arm 1's share of "
        "the net force; **ref_gap**: relative cost above the certified reference optimum (negative when an "
        "answer breaks limits to get below it); **solve**: per-call time of `solve`, median and 95th "
        "percentile over the timed instances; **batch**: one `solve_batch` over the set, per instance "
        f"(methods with a vectorised batch only). **time SGM**: shifted geometric mean of the per-instance solve "
        f"time (shift {num(profiles.TIME_SHIFT_US)} µs) over the instances timed for every method, each failure "
        f"(an answer that is not honest) charged {num(profiles.FAILURE_PENALTY)} x the slowest successful solve "
        "on the set, divided by the smallest such mean; 1 is the fastest method.")]
    any_rows = False
    measured = True
    for name in ctx.run.sets:
        summary = ctx.summary(name)
        if summary.empty:
            continue
        any_rows = True
        header = ["method", *[label for _, label, _ in SUMMARY_COLUMNS]]
        rows = []
        for key, r in summary.iterrows():
            rows.append([code(key), *[f(r[col]) for col, _, f in SUMMARY_COLUMNS]])
        n = int(ctx.rows(name)["instance"].nunique())
        blocks.append(Heading(f"Set {name} ({n} instances)"))
        swept = ctx.run.set_meta(name).get("swept")
        if swept:
            blocks.append(Para(f"What is swept: {swept}."))
        ts = time_summary(ctx.rows(name), ctx.run.timing_samples)
        if ts is not None and math.isfinite(ts.charge_us):
            measured = measured and ts.measured
            blocks.append(Para(f"Time SGM over {ts.instances} instances; a failure is charged {fmt(ts.charge_us)} µs."))
        blocks.append(Table(header, rows, [False] + [True] * len(SUMMARY_COLUMNS)))
    if not measured:
        blocks.insert(1, Para("This run recorded each method's median solve time per set, not the time of each "
                              "instance: the time SGM charges every honest answer its method's median, so it ranks "
                              "the methods by median time and penalises failures, but does not see the spread over "
                              "instances."))
    return Section("summary", "Summary per set", blocks) if any_rows else None


SPEED_BASELINE = "s-inverse-qp"


def speed_table(timings: pd.DataFrame, baseline: str = SPEED_BASELINE) -> pd.DataFrame:
    """Per method configuration of one set: solve median and p95 (µs), batch (ns per instance), and the
    ratios of solve and batch time to ``baseline``'s (NaN where either is missing)."""
    t = timings.set_index("method_key")[["solve_us", "solve_us_p95", "batch_ns"]].astype(float)
    base = t.loc[baseline] if baseline in t.index else pd.Series({"solve_us": np.nan, "batch_ns": np.nan})
    t["solve_ratio"] = t["solve_us"] / base["solve_us"]
    t["batch_ratio"] = t["batch_ns"] / base["batch_ns"]
    return t.sort_values("solve_us")


def section_speed(ctx: Context) -> Section | None:
    """The speed table of every set where the suite's own solver ran, as ratios to it."""
    blocks: list = [Para(
        f"Per-call `solve` time (median and p95 over the timed instances) and one `solve_batch` over the whole "
        f"set per instance, measured side by side in this run, and each as a ratio to `{SPEED_BASELINE}` (the "
        "suite's own exact limit-aware solver); below 1 is faster. Methods without a vectorised batch show –. "
        "`ldbench speed` measures the same on the whole of `random`.")]
    for name in ctx.run.sets:
        t = ctx.timings(name)
        if t is None or t.empty or SPEED_BASELINE not in set(t["method_key"]):
            continue
        table = speed_table(t)
        rows = [[code(k), fmt(r.solve_us), fmt(r.solve_us_p95), fmt(r.batch_ns), fmt(r.solve_ratio), fmt(r.batch_ratio)]
                for k, r in table.iterrows()]
        blocks.append(Heading(f"Set {name}"))
        blocks.append(Table(["method", "solve median (µs)", "solve p95 (µs)", "batch (ns/instance)",
                             f"solve / {SPEED_BASELINE}", f"batch / {SPEED_BASELINE}"], rows,
                            [False, True, True, True, True, True]))
    return Section("speed", "Speed", blocks) if len(blocks) > 1 else None


def _profile_panel(data: ProfileData, title: str, xlabel: str) -> figs.Panel:
    finite = data.ratios[np.isfinite(data.ratios)]
    top = max(2.0, float(finite.max()) * 1.5) if finite.size else 2.0
    taus = np.unique(np.concatenate([[1.0], finite, [top]]))
    rho = profiles.profile(data.ratios, taus)
    series = [figs.Series(taus, 100.0 * rho[:, j], key=k, step=True) for j, k in enumerate(data.keys)]
    return figs.Panel(title, xlabel, "instances within the factor (%)", series, xlog=top > 10, ylog=False, ylim=(-2, 102))


def section_profiles(ctx: Context) -> Section | None:
    blocks: list = [Para(
        "How to read: a curve gives, for each factor tau on the x axis, the share of instances on which the "
        "method was within tau times the best method on that instance; its height at tau = 1 is the share of "
        "instances where it was the best, its height at the right edge the share it answered at all, so a curve "
        "higher and further to the left is better (Dolan & Moré 2002). Failures count as infinitely slow (or "
        f"inaccurate): for time, an answer that is not honest; for accuracy, an answer that is not `solved`, "
        f"misses `L f = Y` by more than {num(RESIDUAL_LIMIT)} or breaks a limit. Accuracy is |ref_gap| on the "
        f"instances with a certified reference optimum, gaps below {num(GAP_TIE)} counting as ties.")]
    made = False
    sweeps = set(swept_sets(ctx.run)) | set(share_sets(ctx.run))
    for name in ctx.run.sets:
        if name in sweeps:
            continue  # a sweep is read against its parameter (next section), not pooled
        rows = ctx.rows(name)
        panels = []
        tp = time_profile(rows, ctx.run.timing_samples)
        ap = accuracy_profile(rows)
        if tp is not None:
            panels.append(_profile_panel(tp, f"{name}: solve time ({tp.instances} instances)", "time ratio to the fastest, tau (-)"))
        if ap is not None:
            panels.append(_profile_panel(ap, f"{name}: accuracy ({ap.instances} instances)", "|ref_gap| ratio to the best, tau (-)"))
        if not panels:
            continue
        made = True
        fig = figs.line_panels(panels, ctx.palette, ncols=2, panel_size=(3.6, 2.4))
        caption = f"Performance profiles on {name}: solve time and accuracy (|ref_gap|)."
        if tp is not None and not tp.measured:
            caption += (" This run recorded only each method's median solve time, so the time profile charges every "
                        "instance that median: it separates methods and failures, not the spread over instances.")
        blocks.append(ctx.figure(fig, f"profile-{name}", caption))
    return Section("profiles", "Performance profiles", blocks) if made else None


def _sweep_label(ctx: Context, name: str) -> tuple[str, bool | None]:
    """The axis label of a set's swept parameter (with its unit) and whether it is log-spaced (None: unknown)."""
    meta = ctx.run.set_meta(name)
    label = str(meta.get("sweep_label") or "swept parameter")
    unit = meta.get("sweep_unit")
    if unit and "(" not in label:
        label = f"{label} ({unit})"
    log = meta.get("sweep_log")
    return label, (bool(log) if log is not None else None)


def section_sweeps(ctx: Context) -> Section | None:
    names = swept_sets(ctx.run)
    if not names:
        return None
    blocks: list = [Para(
        "For each swept set: the metrics against the swept parameter per method (the worst residual and the "
        "largest force and torque component of the answers with status `solved` at each value), and the "
        "breakdown point of each method: the first sweep value, in the order the set walks towards the stress, "
        "where a status is not `solved` (an `infeasible` verdict that the reference confirms excepted), the "
        f"residual exceeds {num(RESIDUAL_LIMIT)}, or the largest force or torque component changes by more than "
        f"{num(JUMP_FACTOR)}x from the previous value (changes below {num(JUMP_FLOOR)} N or N·m are round-off).")]
    for name in names:
        rows = ctx.rows(name)
        label, xlog = _sweep_label(ctx, name)
        keys = sorted(rows["method_key"].unique())
        curves = {k: sweep_curves(rows, k) for k in keys}
        order = sweep_order(rows)
        towards_lower = len(order) > 1 and order[-1] < order[0]  # drawn so that the stress grows to the right
        x_of = lambda c: c.index.to_numpy(dtype=float)

        def panel(title, ylabel, column, scale=1.0, **kw):
            series = [figs.Series(x_of(c), scale * c[column].to_numpy(float), key=k) for k, c in curves.items()]
            return figs.Panel(title, label, ylabel, series, xlog=xlog, xinvert=towards_lower, **kw)

        bds = {k: breakdown_point(c) for k, c in curves.items()}
        worst = {k: _max(c["residual"]) for k, c in curves.items()}
        for c in curves.values():
            c["residual"] = np.maximum(c["residual"], RESIDUAL_FLOOR)
        panels = [
            panel("worst residual", "residual of L f = Y (-)", "residual", ylog=True,
                  hline=(RESIDUAL_LIMIT, f"residual limit {num(RESIDUAL_LIMIT)}")),
            panel("largest force component", "max |F_ij| (N)", "force"),
            panel("largest wrist-torque component", "max |n_ij| (N·m)", "torque"),
        ]
        if (rows["status"] != "solved").any():
            panels.append(panel("answers with status solved", "status solved (%)", "solved", 100.0, ylog=False, ylim=(-3, 103)))
        solved = rows[rows["status"] == "solved"]
        if not solved["within_limits"].astype(bool).all():
            panels.append(panel("answers within the limits", "within limits (%)", "within_limits", 100.0, ylog=False, ylim=(-3, 103)))
        blocks.append(Heading(f"Set {name}"))
        meta = ctx.run.set_meta(name)
        about = [f"{label}: {meta[key]}" for key, label in (("swept", "What is swept"), ("end", "At the end"))
                 if meta.get(key)]
        if meta.get("stresses"):
            stresses = meta["stresses"]
            about.append("Stresses: " + (", ".join(f"`{x}`" for x in stresses) if isinstance(stresses, list) else str(stresses)))
        if about:
            blocks.append(Para(". ".join(a.rstrip(".") for a in about) + "."))
        fig = figs.line_panels(panels, ctx.palette, ncols=2, markers=True)
        direction = " The x axis runs from the first to the last value of the sweep (the set walks towards the stress)." if towards_lower else ""
        blocks.append(ctx.figure(fig, f"sweep-{name}", f"{name}: metrics against {label} per method; a gap is a "
                                 f"sweep value where the method gave no answer.{direction}"))
        ctx.breakdowns[name] = bds
        table = [[code(k), sweep_value(b.value) if b.value is not None else "none", b.reason, fmt(worst[k])]
                 for k, b in bds.items()]
        blocks.append(Table(["method", f"breakdown at {label}", "reason", "worst residual over the sweep"], table,
                            [False, True, False, True]))
    return Section("sweeps", "Singularity and stress sweeps", blocks)


def section_trajectories(ctx: Context) -> Section | None:
    names = trajectory_sets(ctx.run)
    if not names:
        return None
    blocks: list = [Para(
        "Forces and wrist torques of each arm over time per method (2-norms of F_i and n_i), and with arms the "
        "largest joint-torque ratio |tau_ij| / tau_max_ij. Long trajectories are drawn with the minimum and "
        "maximum of each short time bucket, so spikes stay visible; the rates in the table use every sample: "
        "the largest change of an arm's force (or wrist torque) 2-norm-wise between consecutive samples, per second.")]
    for name in names:
        rows = ctx.rows(name).sort_values("instance")
        keys = sorted(rows["method_key"].unique())
        traj_names = list(dict.fromkeys(rows["name"]))[:MAX_TRAJECTORIES]
        rate_rows = []
        for traj in traj_names:
            tr = rows[rows["name"] == traj]
            series = {p: [] for p in ("F1", "F2", "n1", "n2", "tau")}
            has_tau = "tau_ratio" in tr and tr["tau_ratio"].notna().any()
            for k in keys:
                g = tr[tr["method_key"] == k].sort_values("t")
                if g.empty:
                    continue
                t = g["t"].to_numpy(float)
                f = g[[f"f{j}" for j in range(12)]].to_numpy(float)
                for part, sl in (("F1", slice(0, 3)), ("n1", slice(3, 6)), ("F2", slice(6, 9)), ("n2", slice(9, 12))):
                    x, y = figs.decimate(t, np.linalg.norm(f[:, sl], axis=1))
                    series[part].append(figs.Series(x, y, key=k))
                if has_tau:
                    x, y = figs.decimate(t, g["tau_ratio"].to_numpy(float))
                    series["tau"].append(figs.Series(x, y, key=k))
                rates = trajectory_rates(g)
                force, torque = _force_norms(g)
                rate_rows.append([k, traj, fmt(rates["force_rate"]), fmt(rates["torque_rate"]), fmt(_max(force)),
                                  fmt(_max(torque)), fmt(_max(g["tau_ratio"])) if has_tau else "–"])
            panels = [
                figs.Panel("arm 1 force", "time t (s)", "|F1| (N)", series["F1"], xlog=False, ylog=False),
                figs.Panel("arm 2 force", "time t (s)", "|F2| (N)", series["F2"], xlog=False, ylog=False),
                figs.Panel("arm 1 wrist torque", "time t (s)", "|n1| (N·m)", series["n1"], xlog=False, ylog=False),
                figs.Panel("arm 2 wrist torque", "time t (s)", "|n2| (N·m)", series["n2"], xlog=False, ylog=False),
            ]
            if has_tau:
                panels.append(figs.Panel("joint torques", "time t (s)", "max |tau_ij| / tau_max_ij (-)", series["tau"],
                                         xlog=False, ylog=False, hline=(1.0, "joint-torque limit")))
            blocks.append(Heading(f"Set {name}, trajectory {traj}"))
            fig = figs.line_panels(panels, ctx.palette, ncols=2)
            blocks.append(ctx.figure(fig, f"trajectory-{name}-{traj}", f"{name} / {traj}: forces and torques over time per method."))
        header = ["method", "trajectory", "largest force rate (N/s)", "largest torque rate (N·m/s)",
                  "largest force component (N)", "largest torque component (N·m)", "largest joint-torque ratio"]
        ctx.rates[name] = pd.DataFrame(rate_rows, columns=header)
        rate_rows = [[code(r[0]), *r[1:]] for r in sorted(rate_rows, key=lambda r: (r[0], r[1]))]
        blocks.append(Table(header, rate_rows, [False, False, True, True, True, True, True]))
    return Section("trajectories", "Trajectories", blocks)


def section_sharing(ctx: Context) -> Section | None:
    names = share_sets(ctx.run)
    if not names:
        return None
    blocks: list = [Para(
        "Arm 1's share of the net force, share1 = (L1 f1)_F . Y_F / |Y_F|^2, against the c1 the instance asks "
        "for. The S-inverse run with the instance's own c1 (`c1=instance`) should lie on the dashed line "
        "share1 = c1 (eqs. 20-22); every other method on the same set shows the share it picks by itself.")]
    for name in names:
        rows = ctx.rows(name)
        keys = sorted(rows["method_key"].unique())
        series = []
        table = []
        c1 = sweep_order(rows)
        for k in keys:
            g = rows[rows["method_key"] == k]
            by = g.groupby("sweep")["share1"].median().reindex(c1)
            series.append(figs.Series(c1, by.to_numpy(float), key=k))
            dev = np.abs(g["share1"].to_numpy(float) - g["sweep"].to_numpy(float))
            table.append([code(k), fmt(_median(g["share1"])), fmt(np.nanmin(g["share1"]) if g["share1"].notna().any() else np.nan),
                          fmt(_max(g["share1"])), fmt(_max(dev))])
        lo, hi = (float(np.nanmin(c1)), float(np.nanmax(c1))) if c1.size else (0.0, 1.0)
        series.append(figs.Series(np.array([lo, hi]), np.array([lo, hi]), label="share1 = c1 (requested)", reference=True))
        label, _ = _sweep_label(ctx, name)
        panel = figs.Panel(f"load sharing on {name}", label if label != "swept parameter" else "c1 of the instance (-)",
                           "share1, arm 1's share of the net force (-)", series, xlog=False, ylog=False)
        blocks.append(Heading(f"Set {name}"))
        blocks.append(ctx.figure(figs.line_panels([panel], ctx.palette, ncols=1, panel_size=(5.6, 3.0), markers=True),
                                 f"sharing-{name}", f"share1 against c1 on {name}, per method."))
        blocks.append(Table(["method", "share1 median", "share1 min", "share1 max", "largest |share1 - c1|"], table,
                            [False, True, True, True, True]))
    return Section("sharing", "Load sharing", blocks)


INVARIANCE_CHECKS = {"units": "units (m -> mm)", "exchange": "arm exchange", "rotation": "rotation"}


def invariance_frame(inv: pd.DataFrame | None) -> pd.DataFrame | None:
    """Per method and check: the largest relative difference of the force and torque part over the sets of
    the run, the set where it occurs, and the number of compared instances."""
    if inv is None or inv.empty or not {"method_key", "check", "max_rel_force", "max_rel_torque"} <= set(inv):
        return None
    inv = inv.assign(_worst=inv[["max_rel_force", "max_rel_torque"]].max(axis=1))
    out = []
    for (key, check), g in inv.groupby(["method_key", "check"], sort=True):
        worst = g.sort_values("_worst", ascending=False, na_position="last").iloc[0]
        out.append({
            "method_key": key, "check": check,
            "force": _max(g["max_rel_force"]), "torque": _max(g["max_rel_torque"]),
            "set": worst["set"] if "set" in g and np.isfinite(worst["_worst"]) else "",
            "compared": int(g["n_compared"].sum()) if "n_compared" in g else -1,
            "status_changed": int(g["n_status_changed"].sum()) if "n_status_changed" in g else 0,
        })
    return pd.DataFrame(out)


def section_invariance(ctx: Context) -> Section | None:
    frame = invariance_frame(ctx.run.invariance)
    if frame is None:
        return None
    checks = [c for c in INVARIANCE_CHECKS if c in set(frame["check"])] + sorted(set(frame["check"]) - set(INVARIANCE_CHECKS))
    header = ["method"]
    for c in checks:
        label = INVARIANCE_CHECKS.get(c, c)
        header += [f"{label}: force", f"{label}: torque"]
    header += ["instances compared", "status changed"]
    rows = []
    for key, g in frame.groupby("method_key", sort=True):
        by = g.set_index("check")
        row = [code(key)]
        for c in checks:
            row += [fmt(by.loc[c, "force"]), fmt(by.loc[c, "torque"])] if c in by.index else ["–", "–"]
        row += [str(int(g["compared"].sum())), str(int(g["status_changed"].sum()))]
        rows.append(row)
    text = ("Largest relative difference of the answer, over the sets of the run, after a change of length unit "
            "(m to mm), an exchange of the two arms, and a rotation of the world frame, each mapped back before "
            "comparing (force and torque parts apart, relative to the larger of the answer and the load). An "
            "invariant method shows round-off, about 1e-16 to 1e-12. A method whose parameters favour one arm "
            "(the S-inverse with c1 other than 0.5) changes under the exchange by design.")
    if "rotation" in checks:
        text += " Box bounds are removed for the rotation check (they are not rotation-invariant)."
    return Section("invariance", "Invariance", [Para(text), Table(header, rows, [False] + [True] * (len(header) - 1))])


VALIDATION_SAMPLE = 40  # instances per arm set, evenly spaced, the same for every method


def _evenly_spaced(ids: np.ndarray, count: int) -> np.ndarray:
    ids = np.unique(ids)
    if ids.size <= count:
        return ids
    return ids[np.unique(np.round(np.linspace(0, ids.size - 1, count)).astype(int))]


def section_validation(ctx: Context) -> Section | None:
    """The closed-chain simulation of ``bench.validate`` on a sample of each arm set's answers."""
    try:
        from . import validate
    except ImportError:  # Pinocchio missing: the section is left out
        return None
    names = [n for n in ctx.run.sets if "tau_ratio" in ctx.rows(n) and ctx.rows(n)["tau_ratio"].notna().any()]
    tables = []
    for name in names:
        pset = ctx.run.problem_set(name)
        if pset is None or not pset.has_arms:
            continue
        rows = ctx.rows(name)
        chosen = _evenly_spaced(rows["instance"].to_numpy(), VALIDATION_SAMPLE)
        frame = validate.validate_results(pset, rows[rows["instance"].isin(chosen)])
        summary = validate.summarise(frame)
        if not summary.empty:
            tables.append((name, len(chosen), summary))
    if not tables:
        return None
    errs = validate.ERROR_COLUMNS
    columns = [
        ("force (N)", ["force_err1", "force_err2"]), ("torque (N·m)", ["torque_err1", "torque_err2"]),
        ("internal force (N)", ["internal_force_err"]), ("internal torque (N·m)", ["internal_torque_err"]),
        (f"CoM acceleration ({errs['acc_force_err']})", ["acc_force_err"]),
        (f"angular acceleration ({errs['acc_torque_err']})", ["acc_torque_err"]),
        (f"joint acceleration ({errs['qdd_err']})", ["qdd_err"]), (f"grasp twist ({errs['twist_err']})", ["twist_err"]),
    ]
    blocks: list = [Para(
        "Each answer's joint torques tau_i = b_i + J_i^T f_i (eq. 1) are applied to one Pinocchio model of both arms "
        "holding the box by rigid grasps (constrained dynamics, no grasp matrix and no Jacobian transpose in the "
        "check); the table gives the largest difference between the simulation and the plan: the constraint "
        "wrenches at the grasps against f, the internal wrench, the box's and the joints' accelerations, and the "
        f"grasp twists. **agree %**: answers whose every error is within {num(validate.TOLERANCE_ABS)} + "
        f"{num(validate.TOLERANCE_REL)} x the size of the compared quantity. Up to {VALIDATION_SAMPLE} instances per "
        "set, evenly spaced, the same for every method; only answers with status `solved` are checked.")]
    for name, sampled, summary in tables:
        header = ["method", "checked", *[label for label, _ in columns], "agree %"]
        rows = []
        for _, r in summary.sort_values("method").iterrows():
            rows.append([code(str(r["method"])), str(int(r["checked"])),
                         *[fmt(max(float(r[c]) for c in cols)) for _, cols in columns], pct(r["agree"])])
        blocks.append(Heading(f"Set {name} ({sampled} instances sampled)"))
        blocks.append(Table(header, rows, [False] + [True] * (len(header) - 1)))
    return Section("validation", "Physical validation", blocks)


# --- notes: findings the data shows, each with its number ---------------------------------------------

def _keys(keys: Sequence[str]) -> str:
    return ", ".join(f"`{k}`" for k in keys)


def _notes_invariance(ctx: Context) -> list[str]:
    frame = invariance_frame(ctx.run.invariance)
    if frame is None:
        return []
    units = frame[frame["check"] == "units"].set_index("method_key")
    if units.empty:
        return []
    worst = units[["force", "torque"]].max(axis=1)
    dependent = worst[worst > 1e-6].sort_values(ascending=False)
    invariant = worst[worst <= 1e-9]
    if dependent.empty:
        if len(invariant):
            return [f"Every method's answer is independent of the length unit: the largest change from metres to "
                    f"millimetres is {fmt(worst.max())} (relative)."]
        return []
    shown = list(dependent.items())[:5]
    parts = ", ".join(f"`{k}` by {fmt(v)} (on `{units.loc[k, 'set']}`)" for k, v in shown)
    if len(dependent) > len(shown):
        parts += f", and {len(dependent) - len(shown)} more configurations by {fmt(dependent.min())} or more"
    text = f"Answers that depend on the length unit (relative change from metres to millimetres): {parts}"
    if len(invariant):
        text += (f"; {len(invariant)} configurations, among them {_keys(sorted(invariant.index)[:3])}, stay within "
                 f"{fmt(invariant.max())}")
    return [text + "."]


def _notes_speed(ctx: Context) -> list[str]:
    fastest: dict[str, list[tuple[str, str, float]]] = {}
    for name in ctx.run.sets:
        rel = ctx.summary(name)["sgm_relative"].dropna()
        if len(rel) < 2:
            continue
        fastest.setdefault(rel.idxmin(), []).append((name, rel.idxmax(), float(rel.max())))
    notes = []
    for key, entries in fastest.items():
        slow: dict[str, list[tuple[str, float]]] = {}
        for name, slowest, ratio in entries:
            slow.setdefault(slowest, []).append((name, ratio))
        parts = []
        for slowest, where in slow.items():
            ratios = [r for _, r in where]
            span = fmt(ratios[0]) if len(ratios) == 1 else f"{fmt(min(ratios))}x to {fmt(max(ratios))}"
            sets = f"`{where[0][0]}`" if len(where) == 1 else f"{len(where)} sets"
            parts.append(f"`{slowest}` takes {span}x as long on {sets}")
        notes.append(f"`{key}` is the fastest method by shifted geometric mean of solve time on "
                     f"{_keys([e[0] for e in entries])}; the slowest there: {'; '.join(parts)}.")
    return notes


def _notes_honesty(ctx: Context) -> list[str]:
    notes = []
    sol = ctx.run.solutions
    if "lie" in sol:
        lies = sol[sol["lie"].astype(bool)]
        for (name, key), g in lies.groupby(["set", "method_key"]):
            total = int(((sol["set"] == name) & (sol["method_key"] == key)).sum())
            statuses = ", ".join(f"`{v}` x{c}" for v, c in g["status"].value_counts().items())
            notes.append(f"`{key}` misreports its status on {len(g)} of {total} instances of `{name}` ({statuses}): "
                         f"the facts contradict the status it returned.")
    for name in ctx.run.sets:
        rows = ctx.rows(name)
        groups: dict[tuple, list[str]] = {}
        for key, g in rows[rows["status"] != "solved"].groupby("method_key"):
            total = int((rows["method_key"] == key).sum())
            counts = ", ".join(f"`{v}` x{c}" for v, c in g["status"].value_counts().items())
            groups.setdefault((len(g), total, counts, int(g["honest"].astype(bool).sum())), []).append(key)
        for (count, total, counts, confirmed), keys in groups.items():
            who = _keys(keys) if len(keys) <= 3 else f"{len(keys)} configurations ({_keys(keys)})"
            text = f"On `{name}`, {who} {'does' if len(keys) == 1 else 'do'} not return `solved` on {count} of {total} instances ({counts})"
            if confirmed == count:
                text += ": every one an `infeasible` verdict that the reference confirms"
            elif confirmed:
                text += f"; {confirmed} of them are `infeasible` verdicts that the reference confirms"
            notes.append(text + ".")
    return notes


def _notes_breakdown(ctx: Context) -> list[str]:
    notes = []
    for name, bds in ctx.breakdowns.items():
        label, _ = _sweep_label(ctx, name)
        groups: dict[tuple, list[str]] = {}
        for key, b in sorted(bds.items()):
            if b.value is not None:
                groups.setdefault((b.value, b.kind), []).append(key)
        for (value, kind), keys in groups.items():
            if len(keys) == 1:
                notes.append(f"On `{name}`, `{keys[0]}` breaks down at {label} = {sweep_value(value)} ({bds[keys[0]].reason}).")
            else:
                who = _keys(keys) if len(keys) <= 3 else f"{len(keys)} configurations ({_keys(keys)})"
                notes.append(f"On `{name}`, {who} break down at {label} = {sweep_value(value)} ({kind}).")
        steady = sorted(k for k, b in bds.items() if b.value is None)
        if steady and groups:
            notes.append(f"On `{name}`, {len(steady)} of {len(bds)} method configurations hold over the whole sweep "
                         f"({_keys(steady[:4])}{', ...' if len(steady) > 4 else ''}).")
    return notes


def _notes_limits(ctx: Context) -> list[str]:
    notes = []
    sweeps = set(swept_sets(ctx.run)) | set(share_sets(ctx.run))
    for name in ctx.run.sets:
        s = ctx.summary(name)
        if name in sweeps or s["within_limits"].min() >= 1.0:
            continue
        best, worst = s["within_limits"].idxmax(), s["within_limits"].idxmin()
        notes.append(f"On `{name}` the answers of `{worst}` stay within the limits on {pct(s.loc[worst, 'within_limits'])} % "
                     f"of the instances, those of `{best}` on {pct(s.loc[best, 'within_limits'])} %.")
    return notes


def section_notes(ctx: Context) -> Section | None:
    notes = []
    for make in (_notes_speed, _notes_invariance, _notes_limits, _notes_honesty, _notes_breakdown):
        notes.extend(make(ctx))
    if not notes:
        return None
    return Section("notes", "Notes", [Para("Findings read off this run's data; each number is computed from the tables above."),
                                      Bullets(notes)])


SECTIONS: list[Callable[[Context], Section | None]] = [
    section_provenance, section_summary, section_speed, section_profiles, section_sweeps, section_trajectories,
    section_sharing, section_invariance, section_validation, section_notes,
]


# =====================================================================================================
# Rendering

def _md_inline(text: str) -> str:
    return text.replace("|", "\\|")


def _md_table(t: Table) -> list[str]:
    align = t.numeric or [False] * len(t.header)
    lines = ["| " + " | ".join(_md_inline(h) for h in t.header) + " |",
             "|" + "|".join("---:" if a else "---" for a in align) + "|"]
    lines += ["| " + " | ".join(_md_inline(c) for c in row) + " |" for row in t.rows]
    return lines


def render_markdown(title: str, intro: list, sections: Sequence[Section], out_dir: Path) -> str:
    lines = [f"# {title}", ""]
    for block in intro:
        lines += [block.text, ""] if isinstance(block, Para) else []
    lines += ["Contents: " + " · ".join(f"[{s.title}](#{_md_anchor(s.title)})" for s in sections), ""]
    for s in sections:
        lines += [f"## {s.title}", ""]
        for b in s.blocks:
            if isinstance(b, Para):
                lines += [b.text, ""]
            elif isinstance(b, Heading):
                lines += [f"### {b.text}", ""]
            elif isinstance(b, Bullets):
                lines += [f"- {item}" for item in b.items] + [""]
            elif isinstance(b, Table):
                lines += _md_table(b) + [""]
            elif isinstance(b, Fig):
                svg = b.saved.svg_path.relative_to(out_dir).as_posix()
                png = b.saved.png_path.relative_to(out_dir).as_posix()
                lines += [f"![{b.caption}]({svg})", "", f"*{b.caption}* ([PNG]({png}))", ""]
    return "\n".join(lines).rstrip() + "\n"


def _md_anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", title.lower()).replace(" ", "-")


def _html_inline(text: str) -> str:
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0 auto;max-width:1400px;padding:1rem 1.5rem;
color:#1b1b1b;line-height:1.45}
h1{font-size:1.6rem}h2{margin-top:2.2rem;border-bottom:1px solid #ccc;padding-bottom:.2rem}h3{margin-top:1.4rem}
code{font-family:ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;font-size:.92em;background:#f3f3f3;padding:0 .2em;border-radius:3px}
.table-wrap{overflow-x:auto;margin:.6rem 0}
table{border-collapse:collapse;font-size:.8rem}
td:first-child code{white-space:nowrap}
th,td{border:1px solid #d5d5d5;padding:.25rem .45rem;vertical-align:top}
th{background:#f0f0f0;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
tr:nth-child(even) td{background:#fafafa}
figure{margin:1rem 0}
figure svg{display:block;max-width:100%;height:auto}
figcaption{font-size:.9rem;color:#444;margin-top:.3rem}
nav ul{columns:2;padding-left:1.2rem}
"""


def render_html(title: str, intro: list, sections: Sequence[Section]) -> str:
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             f"<title>{html.escape(title)}</title>", f"<style>{_CSS}</style>", "</head>", "<body>",
             f"<h1>{html.escape(title)}</h1>"]
    for block in intro:
        if isinstance(block, Para):
            parts.append(f"<p>{_html_inline(block.text)}</p>")
    parts.append("<nav><ul>" + "".join(f'<li><a href="#{s.anchor}">{html.escape(s.title)}</a></li>' for s in sections)
                 + "</ul></nav>")
    count = 0
    for s in sections:
        parts.append(f'<section id="{s.anchor}"><h2>{html.escape(s.title)}</h2>')
        for b in s.blocks:
            if isinstance(b, Para):
                parts.append(f"<p>{_html_inline(b.text)}</p>")
            elif isinstance(b, Heading):
                parts.append(f"<h3>{_html_inline(b.text)}</h3>")
            elif isinstance(b, Bullets):
                parts.append("<ul>" + "".join(f"<li>{_html_inline(i)}</li>" for i in b.items) + "</ul>")
            elif isinstance(b, Table):
                align = b.numeric or [False] * len(b.header)
                head = "".join(f"<th>{_html_inline(h)}</th>" for h in b.header)
                body = "".join("<tr>" + "".join(
                    f'<td class="num">{_html_inline(c)}</td>' if a else f"<td>{_html_inline(c)}</td>"
                    for c, a in zip(row, align)) + "</tr>" for row in b.rows)
                parts.append(f'<div class="table-wrap"><table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table></div>')
            elif isinstance(b, Fig):
                count += 1
                svg = figs.inline_svg(b.saved.svg, f"fig{count}")
                parts.append(f'<figure class="figure" id="{html.escape(b.saved.name)}">{svg}'
                             f"<figcaption>{_html_inline(b.caption)}</figcaption></figure>")
        parts.append("</section>")
    parts += ["</body>", "</html>"]
    return "\n".join(parts) + "\n"


# =====================================================================================================
# Entry points

def build(run: RunData, out_dir: Path) -> tuple[str, list, list[Section]]:
    """The title, introduction and sections of the report of ``run`` (figures written under ``out_dir``)."""
    figure_dir = out_dir / "figures"
    if figure_dir.is_dir():
        for old in list(figure_dir.glob("*.svg")) + list(figure_dir.glob("*.png")):
            old.unlink()  # figures of an earlier report of this directory would otherwise linger unlinked
    ctx = Context(run, figs.Palette(run.method_keys), figure_dir)
    sections = [s for s in (make(ctx) for make in SECTIONS) if s is not None and s.blocks]
    n_sets = len(run.sets)
    title = f"ldbench report: run {run.run_id}"
    intro = [Para(
        f"This report compares {len(run.method_keys)} method configurations on {n_sets} problem "
        f"set{'s' if n_sets != 1 else ''} ({', '.join(f'`{s}`' for s in run.sets)}). Each section appears only "
        f"when the run has data for it; every number comes from the results directory `{run.run_id}` and every "
        f"time was measured on the machine named under Provenance, so compare times only within this report. "
        f"Written by `ldbench report` (ldbench {__version__}).")]
    return title, intro, sections


def write_report(run_dir, out_dir=None) -> Path:
    """Write ``report.md``, ``report.html`` and ``figures/`` for the results in ``run_dir`` into ``out_dir``
    (default: ``run_dir``); returns the path of ``report.html``."""
    run = load_run(run_dir)
    out = Path(out_dir) if out_dir is not None else run.directory
    out.mkdir(parents=True, exist_ok=True)
    title, intro, sections = build(run, out)
    (out / "report.md").write_text(render_markdown(title, intro, sections, out), encoding="utf-8")
    page = out / "report.html"
    page.write_text(render_html(title, intro, sections), encoding="utf-8")
    return page


def cmd_report(args) -> int:
    page = write_report(args.results, args.out)
    print(f"report: {page.parent / 'report.md'} and {page}")
    return 0


def add_cli(sub) -> None:
    p = sub.add_parser("report", help="write the comparison report (Markdown + HTML with figures) of a run")
    p.add_argument("results", metavar="RESULTS", help="a results directory written by `ldbench run`")
    p.add_argument("--out", metavar="DIR", default=None, help="where to write the report (default: RESULTS)")
    p.set_defaults(handler=cmd_report)
