"""The computations behind the sections, as plain data (tested on their own): per-set summaries, time
summaries, performance-profile data, sweep curves and breakdown points, trajectory rates, the speed table
and the invariance table."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ldbench.bench.report import profiles
from ldbench.bench.report.data import RunData
from ldbench.bench.report.document import fmt, num

RESIDUAL_LIMIT = 1e-6     # an answer with a larger relative residual misses L f = Y (DESIGN section 5)
JUMP_FACTOR = 10.0        # breakdown: the answer changes by more than this factor from one sweep value to the next
GAP_TIE = 1e-9            # accuracy profile: relative cost gaps below this count as ties (solver tolerance)
RESIDUAL_FLOOR = 1e-17    # exact zeros drawn at this value on log axes
MIN_PROFILE_INSTANCES = 10
FORCE_COLS = [f"f{j}" for j in (0, 1, 2, 6, 7, 8)]
TORQUE_COLS = [f"f{j}" for j in (3, 4, 5, 9, 10, 11)]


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
    """(instances x methods) True where the answer fails: it is not honest (DESIGN section 5), or it is
    ``solved`` but breaks a limit of its instance (an answer outside the limits counts as a failure in every
    speed ranking, whether or not the method claims to honour them)."""
    good = rows["honest"].astype(bool) & (rows["within_limits"].astype(bool) | ~rows["status"].eq("solved"))
    frame = rows.assign(_good=good).pivot_table(index="instance", columns="method_key", values="_good", aggfunc="first")
    return ~frame.fillna(False).astype(bool)


def limit_breaks(rows: pd.DataFrame) -> pd.Series:
    """Per method configuration: the share of its rows whose answer is ``solved`` but outside a limit of
    the instance (an honest ``infeasible`` verdict breaks nothing)."""
    broke = rows["status"].eq("solved") & ~rows["within_limits"].astype(bool)
    return broke.groupby(rows["method_key"]).mean()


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
            "utilisation_median": _median(g["utilisation"]) if "utilisation" in g else float("nan"),
            **{f"{col}_median": _median(g[col]) for col in ("ns_force", "ns_torque", "vs_force", "vs_torque")},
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


INTERNAL_FREE_TOL = 1e-6  # N, N·m: an answer with every column of a definition at most this is free under it

# The definitions of internal loading the metrics compute (bench.grade.metrics), each with its columns.
INTERNAL_DEFINITIONS = {
    "ns": ("ns_force", "ns_torque"),   # non-squeezing internal part (Erhart and Hirche 2015)
    "vs": ("vs_force", "vs_torque"),   # virtual stick at the CoM, the paper's eps at c1 = 1/2
}
INTERNAL_MEDIANS = ("ns_force", "ns_torque", "vs_force", "vs_torque", "vl_tension", "vl_shear", "vl_torsion",
                    "vl_bending", "squeeze")


def internal_summary(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per method configuration of one set, over its answers with status ``solved``: the median of
    each internal-loading column (``<col>_median``), the largest of each definition's columns (``<col>_max``),
    the number of solved answers, and per definition whether the method is free of internal loading under
    it (``free_ns``, ``free_vs``: every solved answer within ``INTERNAL_FREE_TOL``; False without any)."""
    out = []
    for key, g in rows.groupby("method_key", sort=True):
        g = g[g["status"].eq("solved")]
        r: dict = {"method_key": key, "solved": len(g)}
        for col in INTERNAL_MEDIANS:
            r[f"{col}_median"] = _median(g[col]) if col in g else float("nan")
        for name, cols in INTERNAL_DEFINITIONS.items():
            worst = [_max(g[c]) for c in cols]
            for c, w in zip(cols, worst):
                r[f"{c}_max"] = w
            r[f"free_{name}"] = bool(len(g)) and all(math.isfinite(w) and w <= INTERNAL_FREE_TOL for w in worst)
        out.append(r)
    return pd.DataFrame(out).set_index("method_key") if out else pd.DataFrame()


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
                 _squeeze=np.where(solved, np.abs(g["squeeze"]) if "squeeze" in g else np.nan, np.nan),
                 _ns_force=np.where(solved, g["ns_force"] if "ns_force" in g else np.nan, np.nan),
                 _bad=np.where(~solved & ~g["honest"].astype(bool).to_numpy(), g["status"], ""))
    by = g.groupby("sweep", sort=False)
    frame = pd.DataFrame({
        "residual": by["_residual"].max(),
        "force": by["_force"].max(),
        "torque": by["_torque"].max(),
        "squeeze": by["_squeeze"].max(),
        "ns_force": by["_ns_force"].max(),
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


SPEED_BASELINE = "s-inverse-qp"


def speed_table(timings: pd.DataFrame, baseline: str = SPEED_BASELINE) -> pd.DataFrame:
    """Per method configuration of one set: solve median and p95 (µs), batch (ns per instance), and the
    ratios of solve and batch time to ``baseline``'s (NaN where either is missing)."""
    t = timings.set_index("method_key")[["solve_us", "solve_us_p95", "batch_ns"]].astype(float)
    base = t.loc[baseline] if baseline in t.index else pd.Series({"solve_us": np.nan, "batch_ns": np.nan})
    t["solve_ratio"] = t["solve_us"] / base["solve_us"]
    t["batch_ratio"] = t["batch_ns"] / base["batch_ns"]
    return t.sort_values("solve_us")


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


# --- limits, effort and a commanded internal load ---------------------------------------------------------

MIN_NORM_KEYS = ("pinv", "s-inverse-qp")  # the minimum-norm force solution: without limits, and limit-aware


def paired_values(rows: pd.DataFrame, column: str, key: str, baseline: str) -> tuple[np.ndarray, np.ndarray]:
    """``column`` of ``key`` and of ``baseline`` on the instances where both answers are ``solved`` and both
    values are finite (two aligned arrays)."""
    solved = rows[rows["status"].eq("solved")]
    wide = solved.pivot_table(index="instance", columns="method_key", values=column)
    if key not in wide or baseline not in wide:
        return np.zeros(0), np.zeros(0)
    a, b = wide[key].to_numpy(dtype=float), wide[baseline].to_numpy(dtype=float)
    both = np.isfinite(a) & np.isfinite(b)
    return a[both], b[both]


def paired_ratio(rows: pd.DataFrame, column: str, key: str, baseline: str) -> np.ndarray:
    """Per instance of ``paired_values``: ``column`` of ``key`` over that of ``baseline`` (finite ratios only)."""
    a, b = paired_values(rows, column, key, baseline)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = a / b
    return ratio[np.isfinite(ratio)]


def _rms(values) -> float:
    v = _finite(values)
    return float(np.sqrt(np.mean(v * v))) if v.size else float("nan")


def closed_loop_summary(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, method configuration) of a closed-loop run (``simulation.parquet``): RMS and
    largest tracking errors, RMS internal-loading errors (both definitions, and the squeeze against its
    reference), the share of saturated and of not-solved steps, the per-step solve time, and the checks
    (largest realised-vs-commanded wrench difference, drift, residual of the true box's equations)."""
    rows = []
    for (scenario, key), g in frame.groupby(["scenario", "method_key"], sort=False):
        rows.append({
            "scenario": scenario, "method_key": key, "steps": len(g),
            "pos_rms": _rms(g["pos_err"]), "pos_max": _max(g["pos_err"]),
            "rot_rms": _rms(g["rot_err"]), "rot_max": _max(g["rot_err"]),
            "ns_force_rms": _rms(g["ns_err_force"]), "ns_torque_rms": _rms(g["ns_err_torque"]),
            "vs_force_rms": _rms(g["vs_err_force"]), "vs_torque_rms": _rms(g["vs_err_torque"]),
            "squeeze_rms": _rms(g["squeeze"] - g["squeeze_ref"]),
            "saturated": _bool_share(g["saturated"]), "not_solved": float((g["status"] != "solved").mean()),
            "solve_us": _median(g["solve_us"]), "solve_us_p95": _p95(g["solve_us"]),
            "wrench_err_force": _max(g["wrench_err_force"]), "wrench_err_torque": _max(g["wrench_err_torque"]),
            "drift_pos": _max(g["drift_pos"]), "drift_rot": _max(g["drift_rot"]),
            "res_force": _max(g["res_force"]), "res_torque": _max(g["res_torque"]),
        })
    return pd.DataFrame(rows)


# --- configurations with identical answers --------------------------------------------------------------

IDENTICAL_TOL = 1e-9  # relative: answers that agree to this on every instance are one answer

F_COLS = [f"f{j}" for j in range(12)]


def identical_groups(rows: pd.DataFrame, tol: float = IDENTICAL_TOL) -> list[list[str]]:
    """The method configurations of one set whose answers agree: the same status and the same honest and
    within-limits verdicts on every instance, and f within ``tol`` x max(1, |f|) where solved. Groups of
    two or more, each sorted, in the order of their first member."""
    keys = sorted(rows["method_key"].unique())
    if len(keys) < 2:
        return []
    by = {k: g.sort_values("instance") for k, g in rows.groupby("method_key")}
    sig = {k: (tuple(g["instance"]), tuple(g["status"]), tuple(g["honest"].astype(bool)),
               tuple(g["within_limits"].astype(bool))) for k, g in by.items()}
    f = {k: np.nan_to_num(g[F_COLS].to_numpy(dtype=float), nan=0.0) for k, g in by.items()}
    groups: list[list[str]] = []
    for k in keys:
        for group in groups:
            first = group[0]
            if sig[first] == sig[k]:
                scale = max(1.0, float(np.abs(f[first]).max(initial=0.0)))
                if float(np.abs(f[first] - f[k]).max(initial=0.0)) <= tol * scale:
                    group.append(k)
                    break
        else:
            groups.append([k])
    return [g for g in groups if len(g) > 1]


FAMILY_LABELS = {"qp-": "QP stacks", "s-inverse": "S-inverse", "pinv": "pseudo-inverse"}


def group_label(keys: list[str]) -> str:
    """A name for a group of identical configurations: their common family, else "identical answers"."""
    for prefix, label in FAMILY_LABELS.items():
        if all(k.startswith(prefix) for k in keys):
            return f"{label}: {len(keys)} configurations, identical answers"
    return f"{len(keys)} configurations, identical answers"


def group_line_label(keys: list[str]) -> str:
    """A group's short name for a figure legend (the caption lists the members)."""
    for prefix, label in FAMILY_LABELS.items():
        if all(k.startswith(prefix) for k in keys):
            return f"{label} ({len(keys)}, identical)"
    return f"{keys[0]} and {len(keys) - 1} identical"
