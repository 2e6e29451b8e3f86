"""Section "Singularity and stress sweeps": metrics against the swept parameter, breakdown points."""

from __future__ import annotations

import numpy as np

from ldbench.bench.report import figures as figs
from ldbench.bench.report.document import Finding, Heading, Para, Section, Table, code, fmt, num, sweep_value
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.stats import (
    JUMP_FACTOR,
    JUMP_FLOOR,
    RESIDUAL_FLOOR,
    RESIDUAL_LIMIT,
    _max,
    breakdown_point,
    group_label,
    group_line_label,
    identical_groups,
    sweep_curves,
    sweep_order,
    swept_sets,
)


SYMLOG_AROUND = 1e-7  # a sweep drawn around a critical value: linear within this distance, logarithmic beyond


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
        around = ctx.run.set_meta(name).get("sweep_around")  # drawn as sweep - around on a symmetric log axis
        towards_lower = len(order) > 1 and order[-1] < order[0]  # drawn so that the stress grows to the right
        x_label = label if around is None else f"{label.split(' (')[0]} - {num(around)} (symmetric log)"
        x_of = (lambda c: c.index.to_numpy(dtype=float)) if around is None else (
            lambda c: c.index.to_numpy(dtype=float) - float(around))
        groups = identical_groups(rows)
        drawn = {g[0]: g for g in groups}
        hidden = {k for g in groups for k in g[1:]}

        def panel(title, ylabel, column, scale=1.0, **kw):
            series = [figs.Series(x_of(c), scale * c[column].to_numpy(float), key=k,
                                  label=group_line_label(drawn[k]) if k in drawn else None)
                      for k, c in curves.items() if k not in hidden]
            if around is not None:
                kw.update(xsymlog=SYMLOG_AROUND)
            return figs.Panel(title, x_label, ylabel, series, xlog=xlog if around is None else False,
                              xinvert=towards_lower, **kw)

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
        if rows["squeeze"].notna().any() and (rows["tau_ratio"].notna().any() if "tau_ratio" in rows else False):
            # arm sets: the internal loading the joint torques stop pinning down as the arms stretch
            panels.append(panel("squeeze along the grasp line", "largest |squeeze| (N)", "squeeze"))
            panels.append(panel("internal force, non-squeezing definition", "largest ns_force (N)", "ns_force"))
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
        same = "".join(f" {group_label(g)}: {', '.join(code(k) for k in g)} (one line)." for g in groups)
        blocks.append(ctx.figure(fig, f"sweep-{name}", f"{name}: metrics against {label} per method; a gap is a "
                                 f"sweep value where the method gave no answer.{direction}{same}"))
        ctx.breakdowns[name] = bds
        table = [[code(k), sweep_value(b.value) if b.value is not None else "none", b.reason, fmt(worst[k])]
                 for k, b in bds.items()]
        blocks.append(Table(["method", f"breakdown at {label}", "reason", "worst residual over the sweep"], table,
                            [False, True, False, True]))
    return Section("sweeps", "Singularity and stress sweeps", blocks)


def findings(ctx: Context) -> list[Finding]:
    """Where the methods break down along each sweep (first breakdown groups), and how many hold."""
    parts = []
    for name, bds in ctx.breakdowns.items():
        label, _ = _sweep_label(ctx, name)
        order = {float(v): i for i, v in enumerate(sweep_order(ctx.rows(name)))}
        groups: dict[tuple, list[str]] = {}
        for key, b in sorted(bds.items()):
            if b.value is not None:
                groups.setdefault((b.value, b.kind), []).append(key)
        held = sum(1 for b in bds.values() if b.value is None)
        if not groups:
            parts.append(f"on `{name}` all {len(bds)} hold over the whole sweep")
            continue
        ranked = sorted(groups.items(), key=lambda kv: order.get(float(kv[0][0]), 0))
        shown = []
        for (value, kind), keys in ranked[:2]:
            who = f"`{keys[0]}`" if len(keys) == 1 else f"{len(keys)} configurations ({_list(keys)})"
            shown.append(f"{who} at {sweep_value(value)} ({kind})")
        rest = sum(len(k) for _, k in ranked[2:])
        text = f"on `{name}`, swept {label}: " + ", then ".join(shown)
        if rest:
            text += f", {rest} more later"
        parts.append(text + f"; {held} of {len(bds)} hold")
    if not parts:
        return []
    return [Finding("Along the singularity and stress sweeps, in the order each set walks towards the stress: "
                    + "; ".join(parts) + ".", "sweeps")]


def _list(keys, limit: int = 3) -> str:
    shown = ", ".join(f"`{k}`" for k in keys[:limit])
    return shown + (", ..." if len(keys) > limit else "")
