"""Sections "Summary per set" and "Speed"."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from ldbench.bench.report import profiles
from ldbench.bench.report.document import Details, Finding, Heading, Para, Section, Table, code, fmt, num, pct
from ldbench.bench.report.sections.context import Context, _slug
from ldbench.bench.report.stats import (IDENTICAL_TOL, SPEED_BASELINE, group_label, identical_groups, limit_breaks,
                                        share_sets, speed_table, swept_sets, time_summary)


def _set_description(name: str) -> str:
    from ldbench import problems
    try:
        return problems.set_info(name).description
    except Exception:  # noqa: BLE001 - a set this installation does not know
        return "–"


SUMMARY_COLUMNS = [  # every column: the CSV next to the report and the collapsed full table
    ("success", "solved %", pct),
    ("within_limits", "within limits %", pct),
    ("honest", "honest %", pct),
    ("utilisation_median", "utilisation median", fmt),
    ("residual_median", "residual median", fmt),
    ("residual_max", "residual max", fmt),
    ("ns_force_median", "ns_force median (N)", fmt),
    ("ns_torque_median", "ns_torque median (N·m)", fmt),
    ("vs_force_median", "vs_force median (N)", fmt),
    ("vs_torque_median", "vs_torque median (N·m)", fmt),
    ("share1_median", "share1 median", fmt),
    ("ref_gap_median", "ref_gap median", fmt),
    ("ref_gap_p95", "ref_gap p95", fmt),
    ("solve_us", "solve median (µs)", fmt),
    ("solve_us_p95", "solve p95 (µs)", fmt),
    ("batch_ns", "batch (ns/instance)", fmt),
    ("sgm_relative", "time SGM (x fastest)", fmt),
]

SHORT_COLUMNS = ("success", "within_limits", "honest", "residual_max", "ns_torque_median", "vs_torque_median",
                 "ref_gap_p95", "solve_us", "batch_ns", "sgm_relative")  # the table a person reads
TIMING_COLUMNS = ("solve_us", "solve_us_p95", "batch_ns", "sgm_relative")  # differ within a group of equal answers


def _short_rows(summary, groups: list[list[str]]) -> list[list[str]]:
    """One row per method configuration, or per group of configurations with identical answers (their
    accuracy columns once, each timing column as the range over the members)."""
    columns = [c for c in SUMMARY_COLUMNS if c[0] in SHORT_COLUMNS]
    grouped = {k: g for g in groups for k in g}
    rows, done = [], set()
    for key, r in summary.iterrows():
        if key in done:
            continue
        members = grouped.get(key, [key])
        done.update(members)
        if len(members) == 1:
            rows.append([code(key), *[f(r[col]) for col, _, f in columns]])
            continue
        cells = []
        for col, _, f in columns:
            values = summary.loc[members, col].astype(float)
            lo, hi = values.min(), values.max()
            cells.append(f(lo) if col not in TIMING_COLUMNS or not np.isfinite(hi) or lo == hi
                         else f"{f(lo)}–{f(hi)}")
        rows.append([f"{group_label(members)} ({', '.join(code(k) for k in members)})", *cells])
    return rows


def _write_csv(ctx: Context, name: str, summary) -> str:
    """Every summary column of one set as ``tables/summary-<set>.csv`` next to the report; its relative path."""
    if ctx.out_dir is None:
        return ""
    folder = ctx.out_dir / "tables"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"summary-{_slug(name)}.csv"
    frame = summary[[c for c, _, _ in SUMMARY_COLUMNS]].copy()
    frame.insert(0, "instances", summary["instances"])
    frame.to_csv(path, float_format="%.6g")
    return path.relative_to(ctx.out_dir).as_posix()


def section_summary(ctx: Context) -> Section | None:
    blocks: list = [Para(
        "One row per method configuration; configurations whose answers agree to "
        f"{num(IDENTICAL_TOL)} (relative) on every instance of a set share one row, their times given as the range "
        "over the members. **solved %**: status `solved`; **within limits %**: the answer "
        "meets every force, wrist-torque and joint-torque limit of the instance; **honest %**: the status agrees "
        "with the facts (`solved` with residual <= 1e-6, and within the limits the method claims to honour, or "
        "`infeasible` where the reference proves infeasibility); **residual**: relative error of `L f = Y`; "
        "**ns_torque**: the non-squeezing internal part of Erhart and Hirche (virtual masses and inertias "
        "at the grasps, shared as the instance asks, equally unless it says otherwise), the larger arm's norm; "
        "**vs_torque**: the virtual stick h = (L2 f2 - L1 f1) / 2 at the CoM, which is the paper's eps "
        "at c1 = 1/2 (section Internal loading compares the definitions, with the force parts); "
        "**ref_gap**: relative cost above the certified reference optimum (negative when an "
        "answer breaks limits to get below it); **solve**: per-call time of `solve`, median over the timed "
        "instances; **batch**: one `solve_batch` over the set, per instance "
        f"(methods with a vectorised batch only). **time SGM**: shifted geometric mean of the per-instance solve "
        f"time (shift {num(profiles.TIME_SHIFT_US)} µs) over the instances timed for every method, each failure "
        f"(an answer that is not honest, or `solved` but outside a limit of its instance) charged "
        f"{num(profiles.FAILURE_PENALTY)} x the slowest successful solve on the set, divided by the smallest such "
        "mean; 1 is the fastest method. Every column of every configuration (also the peak utilisation of the "
        "limits, medians of residual, forces, share1 and ref_gap, the solve p95) is in the full table below each "
        "set and in one CSV file per set in `tables/`.")]
    any_rows = False
    measured = True
    short = [c for c in SUMMARY_COLUMNS if c[0] in SHORT_COLUMNS]
    for name in ctx.run.sets:
        summary = ctx.summary(name)
        if summary.empty:
            continue
        any_rows = True
        n = int(ctx.rows(name)["instance"].nunique())
        blocks.append(Heading(f"Set {name} ({n} instances)"))
        swept = ctx.run.set_meta(name).get("swept")
        if swept:
            blocks.append(Para(f"What is swept: {swept}."))
        ts = time_summary(ctx.rows(name), ctx.run.timing_samples)
        if ts is not None and math.isfinite(ts.charge_us):
            measured = measured and ts.measured
            blocks.append(Para(f"Time SGM over {ts.instances} instances; a failure is charged {fmt(ts.charge_us)} µs."))
        groups = identical_groups(ctx.rows(name))
        blocks.append(Table(["method", *[label for _, label, _ in short]], _short_rows(summary, groups),
                            [False] + [True] * len(short)))
        full = [[code(key), *[f(r[col]) for col, _, f in SUMMARY_COLUMNS]] for key, r in summary.iterrows()]
        blocks.append(Details(f"Every column, one row per configuration, of set {name}",
                              Table(["method", *[label for _, label, _ in SUMMARY_COLUMNS]], full,
                                    [False] + [True] * len(SUMMARY_COLUMNS)), _write_csv(ctx, name, summary)))
    if not measured:
        blocks.insert(1, Para("This run recorded each method's median solve time per set, not the time of each "
                              "instance: the time SGM charges every honest answer its method's median, so it ranks "
                              "the methods by median time and penalises failures, but does not see the spread over "
                              "instances."))
    return Section("summary", "Summary per set", blocks) if any_rows else None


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


# --- findings ----------------------------------------------------------------------------------------------

def _ranked_sets(ctx: Context) -> list[str]:
    """The sets a speed ranking pools: timed, at least two methods, neither a sweep nor the share set."""
    sweeps = set(swept_sets(ctx.run)) | set(share_sets(ctx.run))
    return [n for n in ctx.run.sets if n not in sweeps and ctx.summary(n)["sgm_relative"].notna().sum() >= 2]


def _overall_speed(ctx: Context) -> pd.Series:
    """Per method configuration that ran on every ranked set: the geometric mean over those sets of its time
    SGM relative to the fastest of the set (failures charged), sorted, fastest first."""
    names = _ranked_sets(ctx)
    if not names:
        return pd.Series(dtype=float)
    frame = pd.DataFrame({n: ctx.summary(n)["sgm_relative"] for n in names})
    frame = frame.dropna(how="any")
    return np.exp(np.log(frame).mean(axis=1)).sort_values() if len(frame) else pd.Series(dtype=float)


def _speed_finding(ctx: Context) -> list[Finding]:
    overall = _overall_speed(ctx)
    if len(overall) < 2:
        return []
    names = _ranked_sets(ctx)
    best = overall.index[0]
    first = sum(1 for n in names if ctx.summary(n)["sgm_relative"].idxmin() == best)
    nxt = ", ".join(f"`{k}` {fmt(v / overall.iloc[0])}x" for k, v in list(overall.items())[1:4])
    return [Finding(
        f"Counting every answer that is not honest or breaks a limit of its instance as a failure (charged "
        f"{num(profiles.FAILURE_PENALTY)} x the slowest successful solve of the set), `{best}` is the fastest "
        f"method: its shifted geometric mean of solve time is the smallest on {first} of {len(names)} sets, and "
        f"over those sets the next take {nxt} its time (geometric mean of the per-set ratios).", "summary")]


def _limits_finding(ctx: Context) -> list[Finding]:
    """Which methods give answers outside the instances' limits, and how often (the worst set of each)."""
    worst: dict[str, tuple[float, str]] = {}
    ran: set[str] = set()
    for name in ctx.run.sets:
        breaks = limit_breaks(ctx.rows(name))
        ran |= set(breaks.index)
        for key, share in breaks.items():
            if share > 0 and (key not in worst or share > worst[key][0]):
                worst[key] = (float(share), name)
    if not worst:
        return []
    clean = sorted(ran - set(worst))
    ranked = sorted(worst.items(), key=lambda kv: -kv[1][0])
    shown = "; ".join(f"`{k}` on {pct(v)} % of `{n}`" for k, (v, n) in ranked[:3])
    more = f" (and {len(ranked) - 3} more)" if len(ranked) > 3 else ""
    text = (f"{len(worst)} of {len(ran)} method configurations {'returns' if len(worst) == 1 else 'return'} `solved` answers that break a force, "
            f"wrist-torque or joint-torque limit of their instance, most often {shown}{more}")
    if clean:
        text += f"; {len(clean)} never do ({_keys(clean, 3)})"
    return [Finding(text + ".", "summary")]


def _keys(keys, limit: int = 4) -> str:
    keys = list(keys)
    shown = ", ".join(f"`{k}`" for k in keys[:limit])
    return shown + (f" and {len(keys) - limit} more" if len(keys) > limit else "")


SPEED_SET = "random"  # the set whose per-call times the speed finding quotes (else the largest timed set)


def _per_call_finding(ctx: Context) -> list[Finding]:
    timed = [n for n in _ranked_sets(ctx) if ctx.timings(n) is not None and not ctx.timings(n).empty]
    if not timed:
        return []
    name = SPEED_SET if SPEED_SET in timed else max(timed, key=lambda n: ctx.rows(n)["instance"].nunique())
    s = ctx.summary(name)
    breaks = limit_breaks(ctx.rows(name)).reindex(s.index)
    valid = s[(s["honest"] >= 1.0) & (breaks <= 0) & s["solve_us"].notna()].sort_values("solve_us")
    overall = _overall_speed(ctx)
    best = overall.index[0] if len(overall) and overall.index[0] in valid.index else (
        valid.index[0] if len(valid) else None)
    if best is None:
        return []
    t0 = float(s.loc[best, "solve_us"])
    others = valid.drop(best)
    text = f"Per call on `{name}`, `{best}` takes a median {fmt(t0)} µs"
    if len(others) == 1:
        text += (f"; `{others.index[0]}`, the other configuration whose answers there are all honest and within the "
                 f"limits, takes {fmt(float(others['solve_us'].iloc[0]))} µs ({fmt(float(others['solve_us'].iloc[0]) / t0)}x)")
    elif len(others):
        ratios = others["solve_us"] / t0
        text += (f"; the {len(others)} other configurations whose answers there are all honest and within the "
                 f"limits take {fmt(float(others['solve_us'].min()))} to {fmt(float(others['solve_us'].max()))} µs "
                 f"({fmt(float(ratios.min()))}x to {fmt(float(ratios.max()))}x)")
    batch = s.loc[valid.index, "batch_ns"].dropna()  # batches of answers that are honest and within the limits
    if len(batch):
        if best in batch.index:
            text += f"; batched (`solve_batch` over the set), `{best}` takes {fmt(float(batch[best]))} ns per instance"
        fastest = batch.idxmin()
        if fastest != best:
            text += f", the fastest such batch `{fastest}` {fmt(float(batch[fastest]))} ns"
    return [Finding(text + ".", "speed")]


def findings(ctx: Context) -> list[Finding]:
    """The speed ranking (limit breaks count as failures), who breaks limits, the per-call and batched times."""
    if ctx.run.solutions.empty:
        return []
    return _speed_finding(ctx) + _limits_finding(ctx) + _per_call_finding(ctx)
