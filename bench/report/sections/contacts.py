"""Section "Contact grasps": how hard each method squeezes a box held by friction alone, against the least
squeeze that holds it, how far its answer is from slipping, and what the friction pyramid costs."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ldbench.bench.report import figures as figs
from ldbench.bench.report.document import Finding, Heading, Para, Section, Table, code, fmt, pct
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.stats import _max, _median

PYRAMID_MARK = "cone=pyramid"  # how a pyramid configuration of qp-cvxpy is keyed


def contact_sets(ctx: Context) -> list[str]:
    """Sets whose rows carry the contact metrics (instances with contacts)."""
    sol = ctx.run.solutions
    if "normal_force" not in sol:
        return []
    return [name for name in ctx.run.sets if ctx.rows(name)["normal_force"].notna().any()]


def _share(values) -> float:
    v = pd.Series(values).dropna().astype(bool)
    return float(v.mean()) if len(v) else np.nan


def _relative_excess(g: pd.DataFrame) -> np.ndarray:
    """normal_excess over the exact optimum's normal force (normal_force - normal_excess), per row."""
    base = g["normal_force"].to_numpy(float) - g["normal_excess"].to_numpy(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        return g["normal_excess"].to_numpy(float) / base


def section_contacts(ctx: Context) -> Section | None:
    names = contact_sets(ctx)
    if not names:
        return None
    blocks: list = [Para(
        "Two hands that only press on the object (`problems.Contact`): the friction cone |F_t| <= mu f_z of each "
        "contact (and, for a flat patch, Caron et al.'s centre-of-pressure and yaw-torque bounds) decides whether "
        "the object is held. Every answer is graded on that exact model whatever the method enforces. "
        "**squeeze** is the total normal force f_z,1 + f_z,2 (N); **x least** is that over the least total normal "
        "force that holds the object under all its limits (`grip_min` of the reference; 1 is the least possible "
        "squeeze); **margin** is the friction margin min_i (mu f_z,i - |F_t,i|) in N, how much more tangential "
        "force the weaker contact could take (< 0: it slips); **slip %** counts answers beyond the tolerance "
        "1e-6 + 1e-6 mu f_z; **over the cone** is the normal force an answer adds over the exact-cone optimum "
        "(N; for a method that enforces the inscribed 8-sided pyramid, what the pyramid costs). Rows are all "
        "answers the method returned, whatever their status.")]
    for name in names:
        rows = ctx.rows(name)
        keys = sorted(rows["method_key"].unique())
        table, grip, margin = [], [], []
        for k in keys:
            g = rows[rows["method_key"] == k]
            solved = g[g["status"] == "solved"]
            table.append([code(k), pct(_share(g["slip"])), pct(_share(g["within_limits"])),
                          fmt(_median(solved["normal_force"])), fmt(_median(solved["grip_ratio"])),
                          fmt(_max(solved["grip_ratio"])), fmt(_median(solved["friction_margin"])),
                          fmt(np.nanmin(solved["friction_margin"]) if solved["friction_margin"].notna().any() else np.nan),
                          fmt(_median(solved["normal_excess"])), fmt(_max(solved["normal_excess"]))])
            r = np.sort(solved["grip_ratio"].dropna().to_numpy(float))
            if r.size:
                grip.append(figs.Series(np.linspace(0, 1, r.size), r, key=k, step=True))
            m = np.sort(g["friction_margin"].dropna().to_numpy(float))
            if m.size:
                margin.append(figs.Series(np.linspace(0, 1, m.size), m, key=k, step=True))
        blocks.append(Heading(f"Set {name}"))
        blocks.append(Table(["method", "slip %", "within limits %", "squeeze median (N)", "x least median",
                             "x least max", "margin median (N)", "margin min (N)", "over the cone median (N)",
                             "over the cone max (N)"], table, [False] + [True] * 9))
        panels = []
        if grip:
            panels.append(figs.Panel(f"squeeze over the least on {name}", "fraction of solved instances (sorted)",
                                     "normal force / least that holds (-)", grip, xlog=False,
                                     hline=(1.0, "least squeeze that holds")))
        if margin:
            panels.append(figs.Panel(f"friction margin on {name}", "fraction of answers (sorted)",
                                     "min_i mu f_z - |F_t| (N)", margin, xlog=False, ylog=False,
                                     hline=(0.0, "slipping below")))
        if panels:
            blocks.append(ctx.figure(figs.line_panels(panels, ctx.palette, ncols=2, panel_size=(3.4, 2.3)),
                                     f"contacts-{name}", f"Squeeze against the least and friction margin on {name}, "
                                     "per method (each curve: the method's instances sorted by the value)."))
    cost = pyramid_cost(ctx, names)
    if cost:
        blocks.append(Heading("The cost of the pyramid"))
        blocks.append(Para(
            "The inscribed pyramid with 8 facets keeps every answer inside the cone, at a price: a tangential force "
            "between two of its vertices needs up to 1 / cos(pi / 8) = 1.082 times the normal force. Measured as "
            "the normal force each pyramid configuration adds over the exact-cone optimum, on the instances it "
            "solves (relative: over the cone optimum's normal force):"))
        blocks.append(Table(["set", "method", "instances", "added median (N)", "added max (N)", "added median (%)",
                             "added max (%)", "infeasible where qp-cvxpy (cone) solves"], cost,
                            [False, False] + [True] * 6))
    return Section("contacts", "Contact grasps", blocks)


def pyramid_cost(ctx: Context, names: list[str]) -> list[list[str]]:
    """Per set and pyramid configuration: the normal force it adds over the exact-cone optimum, and the number
    of instances the cone can hold but the pyramid cannot (infeasible verdicts on cone-feasible instances)."""
    out = []
    exact_keys = [k for k in ctx.run.method_keys if k.startswith("qp-cvxpy") and PYRAMID_MARK not in k
                  and "solver=" not in k]
    for name in names:
        rows = ctx.rows(name)
        cone_ok = None
        if exact_keys:
            e = rows[rows["method_key"] == exact_keys[0]].set_index("instance")
            cone_ok = e["status"] == "solved"
        for k in sorted(rows["method_key"].unique()):
            if not (PYRAMID_MARK in k or k.startswith(("qp-osqp", "qp-qpsolvers", "s-inverse-qp"))):
                continue
            g = rows[rows["method_key"] == k]
            solved = g[(g["status"] == "solved") & g["normal_excess"].notna()]
            if solved.empty:
                continue
            rel = _relative_excess(solved)
            lost = "–"
            if cone_ok is not None:
                gi = g.set_index("instance")
                both = cone_ok.index.intersection(gi.index)
                lost = str(int((cone_ok.loc[both] & (gi.loc[both, "status"] == "infeasible")).sum()))
            out.append([code(name), code(k), str(len(solved)), fmt(_median(solved["normal_excess"])),
                        fmt(_max(solved["normal_excess"])), pct(np.nanmedian(rel)), pct(np.nanmax(rel)), lost])
    return out


def contact_notes(ctx: Context) -> list[str]:
    """Notes for the report: methods whose answers slip on every instance of a contact set."""
    notes = []
    for name in contact_sets(ctx):
        rows = ctx.rows(name)
        always = []
        for k in sorted(rows["method_key"].unique()):
            g = rows[rows["method_key"] == k]
            if len(g) and g["slip"].astype(bool).all():
                always.append((k, len(g), _median(g["friction_margin"]), _median(g["normal_force"])))
        if not always:
            continue
        parts = ", ".join(f"`{k}` (squeeze median {fmt(s)} N, friction margin median {fmt(m)} N)" for k, _, m, s in always)
        who = "configuration slips" if len(always) == 1 else "configurations slip"
        notes.append(f"On `{name}`, {len(always)} {who} on every one of its {always[0][1]} instances: {parts}.")
    return notes


def findings(ctx: Context) -> list[Finding]:
    """On the contact sets: which methods' answers slip and how often, and the least squeeze that holds."""
    names = contact_sets(ctx)
    if not names:
        return []
    slip: dict[str, tuple[float, str]] = {}
    keys: set[str] = set()
    for name in names:
        rows = ctx.rows(name)
        for k, g in rows.groupby("method_key"):
            keys.add(k)
            share = _share(g["slip"])
            if np.isfinite(share) and share > 0 and (k not in slip or share > slip[k][0]):
                slip[k] = (share, name)
    sets = ", ".join(f"`{n}`" for n in names)
    if not slip:
        return [Finding(f"On the contact grasps ({sets}) no answer of the {len(keys)} method configurations slips.",
                        "contacts")]
    ranked = sorted(slip.items(), key=lambda kv: -kv[1][0])
    shown = ", ".join(f"`{k}` on {pct(v)} % of `{n}`" for k, (v, n) in ranked[:3])
    held = sorted(keys - set(slip))
    text = (f"On the contact grasps ({sets}), {len(slip)} of {len(keys)} method configurations give answers that "
            f"slip (beyond the friction cone), most often {shown}")
    if held:
        text += f"; {len(held)} never slip ({', '.join(f'`{k}`' for k in held[:3])}{', ...' if len(held) > 3 else ''})"
    return [Finding(text + ".", "contacts")]
