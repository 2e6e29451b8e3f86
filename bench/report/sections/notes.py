"""Section "Notes": findings read off the data, each with its number."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ldbench.bench.report import profiles
from ldbench.bench.report.document import Bullets, Finding, Para, Section, fmt, num, pct, sweep_value
from ldbench.bench.report.sections.contacts import contact_notes
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.sections.internal_loading import summaries_by_set
from ldbench.bench.report.sections.sweeps import _sweep_label
from ldbench.bench.report.stats import (INTERNAL_DEFINITIONS, INTERNAL_FREE_TOL, MIN_NORM_KEYS, _median,
                                        invariance_frame, paired_ratio, paired_values, share_sets,
                                        swept_sets)
from ldbench.problems.instance import VIRTUAL_MASS_SHARE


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
        slowest = rel.idxmax()
        rows = ctx.rows(name)
        mine = rows[rows["method_key"] == slowest]
        good = mine["honest"].astype(bool) & (mine["within_limits"].astype(bool) | ~mine["status"].eq("solved"))
        failed = 1.0 - float(good.mean()) if len(mine) else 0.0
        fastest.setdefault(rel.idxmin(), []).append((name, slowest, float(rel.max()), failed))
    notes = []
    penalty = f"{num(profiles.FAILURE_PENALTY)} x the slowest successful solve"
    for key, entries in fastest.items():
        slow: dict[str, list[tuple[str, float, float]]] = {}
        for name, slowest, ratio, failed in entries:
            slow.setdefault(slowest, []).append((name, ratio, failed))
        parts = []
        for slowest, where in slow.items():
            ratios = [r for _, r, _ in where]
            span = fmt(ratios[0]) if len(ratios) == 1 else f"{fmt(min(ratios))} to {fmt(max(ratios))}"
            sets = f"`{where[0][0]}`" if len(where) == 1 else f"{len(where)} sets"
            worst = max(f for _, _, f in where)
            if worst > 0:
                # The factor then measures the penalty charged for answers that are not honest, not a solve time.
                parts.append(f"`{slowest}`, whose shifted geometric mean is {span}x the fastest on {sets} because "
                             f"up to {pct(worst)} % of its answers are not honest or break a limit, and each is charged the failure "
                             f"penalty ({penalty})")
            else:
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


_DEFINITION_NAMES = {
    "ns": "the non-squeezing definition (ns: Erhart and Hirche's internal part under the instance's virtual masses)",
    "vs": "the virtual stick (vs: h at the CoM, the paper's eps at c1 = 1/2)",
}
_UNITS = {"force": "N", "torque": "N·m", "bending": "N·m"}


def _sets(names: Sequence[str], limit: int = 4) -> str:
    shown = _keys(list(names)[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _own_share(ctx: Context, set_name: str) -> bool:
    """Whether the set's instances set ``extra["virtual_mass_share"]`` (the ns ruler then follows it)."""
    pset = ctx.run.problem_set(set_name)
    return pset is not None and any(VIRTUAL_MASS_SHARE in p.extra for p in pset)


def _notes_internal(ctx: Context) -> list[str]:
    """Which methods are internal-force free under which definition, with numbers, and where the definitions
    reverse each other's verdict."""
    summaries = summaries_by_set(ctx)
    if not summaries:
        return []
    notes = []
    keys = sorted(set().union(*(set(s.index) for s in summaries.values())))
    for name, cols in INTERNAL_DEFINITIONS.items():
        everywhere, somewhere = [], []
        for key in keys:
            ran = {n: s.loc[key] for n, s in summaries.items() if key in s.index}
            free = [n for n, r in ran.items() if r[f"free_{name}"]]
            if not free:
                continue
            worst = max(float(ran[n][f"{c}_max"]) for n in free for c in cols)
            if len(free) == len(ran):
                everywhere.append(f"`{key}` (on {'its set' if len(ran) == 1 else f'all {len(ran)} sets'}, "
                                  f"largest {fmt(worst)} N or N·m)")
            else:
                missed = [n for n in ran if n not in free]
                n0 = missed[0]
                worst_missed = ", ".join(f"{c} median {fmt(ran[n0][f'{c}_median'])} {_UNITS[c.split('_')[1]]}"
                                         for c in cols)
                why = (", whose instances ask for their own virtual-mass share" if name == "ns" and _own_share(ctx, n0)
                       else "")
                somewhere.append(f"`{key}` on {_sets(free)} but not on {_sets(missed)} ({worst_missed} on `{n0}`{why})")
        head = (f"Internal-force free under {_DEFINITION_NAMES[name]}, every solved answer within "
                f"{num(INTERNAL_FREE_TOL)} N and N·m")
        if not everywhere and not somewhere:
            best = min(((max(float(r[f"{c}_max"]) for c in cols), n, k) for n, s in summaries.items()
                        for k, r in s.iterrows() if r["solved"]), default=None)
            if best is not None:
                notes.append(f"No method is internal-force free under {_DEFINITION_NAMES[name]} on any set of this "
                             f"run; the least loaded is `{best[2]}` on `{best[1]}` (largest {fmt(best[0])} N or N·m).")
            continue
        parts = []
        if everywhere:
            parts.append("on every set it ran on: " + ", ".join(everywhere))
        if somewhere:
            parts.append("on some sets only: " + "; ".join(somewhere))
        notes.append(f"{head}: " + "; ".join(parts) + ".")
    for n, s in summaries.items():
        vs_only = s[s["free_vs"] & ~s["free_ns"]]
        ns_only = s[s["free_ns"] & ~s["free_vs"]]
        if vs_only.empty or ns_only.empty:
            continue
        a = ", ".join(f"`{k}` (ns_torque median {fmt(r['ns_torque_median'])} N·m, vl_bending median "
                      f"{fmt(r['vl_bending_median'])} N·m)" for k, r in list(vs_only.iterrows())[:3])
        b = ", ".join(f"`{k}` (vs_torque median {fmt(r['vs_torque_median'])} N·m, vs_force median "
                      f"{fmt(r['vs_force_median'])} N)" for k, r in list(ns_only.iterrows())[:3])
        notes.append(f"On `{n}` the two definitions reverse each other's verdict: free under vs but loaded under ns: "
                     f"{a}; free under ns but loaded under vs: {b}.")
    return notes


def _notes_effort(ctx: Context) -> list[str]:
    """How much joint-torque effort (``tau_effort``) the minimum-norm force solutions cost over ``min-torque``."""
    if "tau_effort" not in ctx.run.solutions:
        return []
    parts = []
    for name in ctx.run.sets:
        rows = ctx.rows(name)
        if "min-torque" not in set(rows["method_key"]):
            continue
        ratios = {k: paired_ratio(rows, "tau_effort", k, "min-torque") for k in MIN_NORM_KEYS}
        shown = [f"`{k}` {fmt(float(np.median(r)))}x (up to {fmt(float(r.max()))}x)" for k, r in ratios.items() if r.size]
        if shown:
            own = rows[(rows["method_key"] == "min-torque") & rows["status"].eq("solved")]
            parts.append(f"on `{name}` " + ", ".join(shown)
                         + f"; `min-torque` squeezes there by a median {fmt(_median(own['squeeze']))} N")
    if not parts:
        return []
    return ["Joint-torque effort tau_effort = sum (tau_ij / tau_max_ij)^2 of the minimum-norm force solution over "
            "that of `min-torque` (Zheng and Luh's criterion against capacity), median per instance: "
            + "; ".join(parts) + ". The least-effort answer is not free of internal loading: it lets the arms "
            "push the object along the directions their joints carry cheaply."]


def _notes_utilisation(ctx: Context) -> list[str]:
    """How much closer to its limits the minimum-norm solution runs than ``min-max`` (peak utilisation)."""
    if "utilisation" not in ctx.run.solutions:
        return []
    notes = []
    sweeps = set(swept_sets(ctx.run)) | set(share_sets(ctx.run))
    for name in ctx.run.sets:
        rows = ctx.rows(name)
        if name in sweeps or "min-max" not in set(rows["method_key"]):
            continue
        parts = []
        for key in MIN_NORM_KEYS:
            own, best = paired_values(rows, "utilisation", key, "min-max")
            if own.size:
                parts.append(f"`{key}` {fmt(float(np.median(own)))} against {fmt(float(np.median(best)))} "
                             f"({fmt(float(np.median(own - best)))} more per instance, median; up to "
                             f"{fmt(float(np.max(own - best)))}; over {own.size} instances)")
        if parts:
            notes.append(f"On `{name}` the minimum-norm solution runs closer to its limits than `min-max`: median "
                         f"peak utilisation max_k g_k(f) / limit_k (1 = at a limit) where both are solved: "
                         + "; ".join(parts) + ".")
    return notes


WARNING_MARK = "warnings: "  # how the runner appends the warnings a call raised to the row's message


def warning_counts(ctx: Context) -> dict[str, tuple[int, int, str]]:
    """Per method configuration with solver warnings: (rows with a warning, rows, the most frequent warning)."""
    sol = ctx.run.solutions
    if sol.empty or "message" not in sol:
        return {}
    marked = sol["message"].fillna("").astype(str).str.contains(WARNING_MARK, regex=False)
    out = {}
    for key, g in sol[marked].groupby("method_key"):
        texts = g["message"].astype(str).str.split(WARNING_MARK, n=1).str[1].str.split("; ").explode()
        out[key] = (len(g), int((sol["method_key"] == key).sum()), str(texts.value_counts().index[0]))
    return out


def _notes_warnings(ctx: Context) -> list[str]:
    counts = warning_counts(ctx)
    if not counts:
        return []
    parts = "; ".join(f"`{k}` on {n} of {total} rows (most often \"{text}\")" for k, (n, total, text) in
                      sorted(counts.items(), key=lambda kv: -kv[1][0]))
    return [f"Warnings raised by a method's calls are kept in the row's `message` (after \"{WARNING_MARK.strip()}\"), "
            f"never printed during the run: {parts}."]


def findings(ctx: Context) -> list[Finding]:
    """Status claims the facts contradict, and the solver warnings of the run."""
    out = []
    sol = ctx.run.solutions
    if "lie" in sol and len(sol):
        lies = sol[sol["lie"].astype(bool)]
        if len(lies):
            per = lies.groupby("method_key").size().sort_values(ascending=False)
            out.append(Finding(f"{len(per)} method configurations misreport their status on some instances (the facts "
                               f"contradict the status they return): " + ", ".join(
                                   f"`{k}` on {n} of {int((sol['method_key'] == k).sum())}" for k, n in per.head(4).items())
                               + ".", "notes"))
    counts = warning_counts(ctx)
    if counts:
        total = sum(n for n, _, _ in counts.values())
        top = max(counts, key=lambda k: counts[k][0])
        out.append(Finding(f"{total} rows of {len(counts)} method configuration{'s' if len(counts) != 1 else ''} carry a solver warning in their "
                           f"`message`, most `{top}` ({counts[top][0]} rows, \"{counts[top][2]}\").", "notes"))
    return out


def section_notes(ctx: Context) -> Section | None:
    notes = []
    for make in (_notes_speed, _notes_invariance, _notes_limits, _notes_honesty, _notes_breakdown, _notes_internal,
                 _notes_effort, _notes_utilisation, contact_notes, _notes_warnings):
        notes.extend(make(ctx))
    if not notes:
        return None
    return Section("notes", "Notes", [Para("Findings read off this run's data; each number is computed from the tables above."),
                                      Bullets(notes)])
