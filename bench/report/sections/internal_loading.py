"""Section "Internal loading": every method under each definition of internal loading the field uses, per
set, and one figure of where the definitions disagree."""

from __future__ import annotations

import numpy as np

from ldbench.bench.report import figures as figs
from ldbench.bench.report.document import Finding, Heading, Para, Section, Table, code, fmt, num
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.stats import INTERNAL_FREE_TOL, internal_summary

FIGURE_SET = "random"   # the set of the scatter panels when the run has it (else the run's largest set)
BEAM_SET = "beam"       # the hand-checkable set of the bending panel
SYMLOG_LINEAR = 0.1     # N, N·m: the scatter axes are linear below this and logarithmic above, so zeros show

COLUMNS = [  # (summary column, header)
    ("ns_force_median", "ns_force (N)"), ("ns_torque_median", "ns_torque (N·m)"),
    ("vs_force_median", "vs_force (N)"), ("vs_torque_median", "vs_torque (N·m)"),
    ("vl_tension_median", "vl_tension (N)"), ("vl_shear_median", "vl_shear (N)"),
    ("vl_torsion_median", "vl_torsion (N·m)"), ("vl_bending_median", "vl_bending (N·m)"),
    ("squeeze_median", "squeeze (N)"),
]

INTRO = (
    "The same answers measured under the definitions of internal loading the field uses (medians over the "
    "answers with status `solved`). **ns**: the non-squeezing internal part f_i = f - f_m of Walker, Freeman "
    "and Marcus (1991) in the form of Erhart and Hirche (2015), f_m = M* L^T (L M* L^T)^-1 L f with virtual "
    "masses and inertias at the grasps, M* = blockdiag(d1 m I, d1 K, d2 m I, d2 K), d1 the instance's "
    "virtual-mass share (1/2 unless the instance sets `virtual_mass_share`; on `share` it is the requested "
    "c1); ns_force and ns_torque are the larger arm's norms. **vl**: the same f_i as the load of the "
    "virtual link between the grasps (Williams and Khatib 1993), taken at the midpoint of the grasp line: "
    "tension (signed, > 0 pulls the grasps apart) and shear force, torsion and bending moment. **vs**: the "
    "virtual stick h = (L2 f2 - L1 f1) / 2 at the CoM (Uchiyama and Dauchez), which is the paper's eps at "
    "c1 = 1/2, so the S-inverse at c1 = 1/2 scores 0 under it by construction and every unequal share shows "
    "in it. **squeeze**: (F1 - F2) . u / 2 along the grasp line, > 0 compresses. **free under**: the "
    "definitions under which every solved answer of the method has both columns at most "
    f"{num(INTERNAL_FREE_TOL)} N / N·m (vl is zero exactly when ns is).")


def _free(r) -> str:
    names = [name for name in ("ns", "vs") if bool(r[f"free_{name}"])]
    return ", ".join(names) if names else "–"


def _figure_set(ctx: Context) -> str | None:
    names = [n for n in ctx.run.sets if not ctx.rows(n).empty]
    if not names:
        return None
    if FIGURE_SET in names:
        return FIGURE_SET
    return max(names, key=lambda n: ctx.rows(n)["instance"].nunique())


def _scatter(ctx: Context, summary, x: str, y: str, title: str, xlabel: str, ylabel: str) -> figs.Panel:
    series = []
    values = []
    for key, r in summary.iterrows():
        px, py = float(r[f"{x}_median"]), float(r[f"{y}_median"])
        if np.isfinite(px) and np.isfinite(py):
            series.append(figs.Series(np.array([px]), np.array([py]), key=key, points=True))
            values += [px, py]
    top = max(values) * 1.5 if values and max(values) > 0 else 1.0
    diagonal = np.concatenate([[0.0], np.geomspace(SYMLOG_LINEAR / 10, top, 60)])
    series.append(figs.Series(diagonal, diagonal, label="equal under both", reference=True))
    return figs.Panel(title, xlabel, ylabel, series, xlog=False, ylog=False, symlog=SYMLOG_LINEAR)


def section_internal_loading(ctx: Context) -> Section | None:
    needed = {"ns_force", "ns_torque", "vs_force", "vs_torque", "vl_bending"}
    if not needed <= set(ctx.run.solutions.columns):
        return None  # a run from before these columns existed
    blocks: list = [Para(INTRO)]
    name = _figure_set(ctx)
    if name is not None:
        summary = internal_summary(ctx.rows(name))
        panels = [
            _scatter(ctx, summary, "vs_torque", "ns_torque", f"torque on {name}", "vs_torque median (N·m)",
                     "ns_torque median (N·m)"),
            _scatter(ctx, summary, "vs_force", "ns_force", f"force on {name}", "vs_force median (N)",
                     "ns_force median (N)"),
        ]
        if BEAM_SET in ctx.run.sets and BEAM_SET != name:
            panels.append(_scatter(ctx, internal_summary(ctx.rows(BEAM_SET)), "vs_torque", "vl_bending",
                                   f"bending on {BEAM_SET}", "vs_torque median (N·m)", "vl_bending median (N·m)"))
        fig = figs.line_panels(panels, ctx.palette, ncols=len(panels), panel_size=(3.0, 2.6))
        blocks.append(ctx.figure(fig, "internal-loading-definitions", (
            f"Where the definitions disagree: each method's median under the virtual stick (x) against the "
            f"non-squeezing part (y) on {name}" + (f", and against the virtual link's bending moment on {BEAM_SET}"
                                                    if len(panels) > 2 else "")
            + f". Axes linear below {num(SYMLOG_LINEAR)} and logarithmic above. A point on the x axis is internal-force "
              "free under ns but not under vs, one on the y axis the reverse; the dashed line is where both agree.")))
    for set_name in ctx.run.sets:
        summary = internal_summary(ctx.rows(set_name))
        if summary.empty:
            continue
        rows = [[code(key), *[fmt(r[col]) for col, _ in COLUMNS], _free(r)] for key, r in summary.iterrows()]
        blocks.append(Heading(f"Set {set_name}"))
        blocks.append(Table(["method", *[h for _, h in COLUMNS], "free under"], rows,
                            [False] + [True] * len(COLUMNS) + [False]))
    return Section("internal-loading", "Internal loading", blocks)


DEFINITION_NAMES = {"ns": "the non-squeezing definition (ns, Erhart and Hirche)",
                    "vs": "the virtual stick (vs, the paper's eps at c1 = 1/2)"}


def summaries_by_set(ctx: Context) -> dict:
    """``internal_summary`` of every set with rows to summarise (none for a run without the ns columns)."""
    if "ns_force" not in ctx.run.solutions:
        return {}
    summaries = {n: internal_summary(ctx.rows(n)) for n in ctx.run.sets}
    return {n: s for n, s in summaries.items() if not s.empty}


def findings(ctx: Context) -> list[Finding]:
    """Under each definition, the methods that are internal-force free on every set they ran on, and one set
    where the two definitions reverse each other's verdict, with its numbers."""
    summaries = summaries_by_set(ctx)
    if not summaries:
        return []
    keys = sorted(set().union(*(set(s.index) for s in summaries.values())))
    parts = []
    for name in ("ns", "vs"):
        free = [k for k in keys if all(bool(s.loc[k, f"free_{name}"]) for s in summaries.values() if k in s.index)]
        if free:
            who = ", ".join(f"`{k}`" for k in free[:4]) + (f" and {len(free) - 4} more" if len(free) > 4 else "")
            parts.append(f"under {DEFINITION_NAMES[name]} {who} {'is' if len(free) == 1 else 'are'} free of internal "
                         f"loading on every set {'it' if len(free) == 1 else 'they'} ran on")
        else:
            parts.append(f"under {DEFINITION_NAMES[name]} none is free on every set")
    text = (f"Internal loading depends on its definition (every solved answer within {num(INTERNAL_FREE_TOL)} N "
            f"and N·m counts as free): " + "; ".join(parts)
            + " (the virtual link of Williams and Khatib, vl, is zero exactly where ns is)")
    for set_name, s in summaries.items():
        vs_only = s[s["free_vs"] & ~s["free_ns"]]
        ns_only = s[s["free_ns"] & ~s["free_vs"]]
        if len(vs_only) and len(ns_only):
            a, ra = vs_only.index[0], vs_only.iloc[0]
            b, rb = ns_only.index[0], ns_only.iloc[0]
            text += (f"; on `{set_name}` they reverse each other: `{a}` is free under vs but carries a median "
                     f"ns_torque of {fmt(ra['ns_torque_median'])} N·m, `{b}` is free under ns but carries a median "
                     f"vs_torque of {fmt(rb['vs_torque_median'])} N·m")
            break
    return [Finding(text + ".", "internal-loading")]
