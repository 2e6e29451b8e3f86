"""Section "Closed loop": each method inside a cooperative controller on simulated arms (``ldbench simulate``)."""

from __future__ import annotations

import numpy as np

from ldbench.bench.report import figures as figs
from ldbench.bench.report.document import Bullets, Finding, Heading, Para, Section, Table, code, fmt, pct
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.stats import closed_loop_summary

ERROR_FLOOR = 1e-9    # errors below (exact zeros at t = 0, round-off) drawn at this value on the log axes

TABLE = [
    ("pos_rms", "position error RMS (m)", fmt), ("pos_max", "position error max (m)", fmt),
    ("rot_rms", "orientation error RMS (rad)", fmt), ("rot_max", "orientation error max (rad)", fmt),
    ("ns_force_rms", "internal error RMS, ns force (N)", fmt), ("ns_torque_rms", "ns torque (N·m)", fmt),
    ("vs_force_rms", "vs force (N)", fmt), ("vs_torque_rms", "vs torque (N·m)", fmt),
    ("squeeze_rms", "squeeze error RMS (N)", fmt), ("saturated", "saturated steps %", pct),
    ("not_solved", "steps not solved %", pct), ("solve_us", "solve median (µs)", fmt),
    ("solve_us_p95", "solve p95 (µs)", fmt),
]


def _scenario_text(info: dict) -> str:
    if not info:
        return "–"
    payload, model = info.get("payload", {}), info.get("model", {})
    parts = [f"{info.get('robot', '?')}, {fmt(payload.get('mass_kg'))} kg"]
    if model and model != payload:
        parts.append(f"model {fmt(model.get('mass_kg'))} kg, CoM off by "
                     f"{fmt(float(np.linalg.norm(model.get('com_m', [0, 0, 0]))))} m, inertia x"
                     f"{fmt(np.asarray(model.get('inertia_kgm2'))[0, 0] / np.asarray(payload.get('inertia_kgm2'))[0, 0])}")
    else:
        parts.append("exact model")
    squeeze = info.get("squeeze")
    if squeeze:
        parts.append(f"squeeze {fmt(squeeze['mean_N'])} N + {fmt(squeeze['amplitude_N'])} N at "
                     f"{fmt(squeeze['frequency_Hz'])} Hz")
    parts.append(f"internal loop {'on (' + info.get('definition', '') + ')' if info.get('loop') else 'off'}")
    parts.append(f"{fmt(info.get('rate_Hz'))} Hz, {fmt(info.get('horizon_s'))} s")
    return "; ".join(parts)


def _exact_model(info: dict) -> bool:
    return bool(info) and info.get("model") == info.get("payload")


def _series(g, column: str, key: str, floor: float | None = None) -> figs.Series:
    y = g[column].to_numpy(float)
    if floor is not None:
        y = np.maximum(y, floor)
    x, y = figs.decimate(g["t"].to_numpy(float), y)
    return figs.Series(x, y, key=key)


def _figure(ctx: Context, scenario: str, rows, keys: list[str]):
    panels = {name: [] for name in ("pos", "rot", "squeeze", "ns", "err", "tau")}
    reference = None
    for key in keys:
        g = rows[rows["method_key"] == key].sort_values("step")
        if g.empty:
            continue
        panels["pos"].append(_series(g, "pos_err", key, ERROR_FLOOR))
        panels["rot"].append(_series(g, "rot_err", key, ERROR_FLOOR))
        panels["squeeze"].append(_series(g, "squeeze", key))
        panels["ns"].append(_series(g, "ns_force", key))
        panels["err"].append(_series(g, "ns_err_force", key, ERROR_FLOOR))
        panels["tau"].append(_series(g, "tau_ratio", key))
        if reference is None:
            reference = g
    info = ctx.run.simulation_meta.get("scenarios", {}).get(scenario, {})
    if info.get("squeeze") and reference is not None:
        x, y = figs.decimate(reference["t"].to_numpy(float), reference["squeeze_ref"].to_numpy(float))
        panels["squeeze"].append(figs.Series(x, y, label="squeeze reference", reference=True))
    t = "time t (s)"
    fig = figs.line_panels([
        figs.Panel("box position error", t, "|x_ref - x| (m)", panels["pos"], xlog=False, ylog=True),
        figs.Panel("box orientation error", t, "|log(R_ref R^T)| (rad)", panels["rot"], xlog=False, ylog=True),
        figs.Panel("realised squeeze", t, "(F1 - F2) . u / 2 (N)", panels["squeeze"], xlog=False, ylog=False),
        figs.Panel("realised internal force (ns)", t, "|F_1,I| (N)", panels["ns"], xlog=False, ylog=False),
        figs.Panel("internal-loading error (ns)", t, "force part (N)", panels["err"], xlog=False, ylog=True),
        figs.Panel("joint torques demanded", t, "max |tau_ij| / tau_max_ij (-)", panels["tau"], xlog=False,
                   ylog=False, hline=(1.0, "joint-torque limit")),
    ], ctx.palette, ncols=2)
    return ctx.figure(fig, f"closed-loop-{scenario}", f"{scenario}: tracking error, realised internal loading and "
                                                      f"joint-torque demand over time per method (errors below "
                                                      f"{ERROR_FLOOR:g} drawn at {ERROR_FLOOR:g}).")


def section_closed_loop(ctx: Context) -> Section | None:
    frame = ctx.run.simulation
    if frame is None or frame.empty:
        return None
    meta = ctx.run.simulation_meta
    summary = closed_loop_summary(frame)
    scenarios = list(dict.fromkeys(frame["scenario"]))
    blocks: list = [Para(
        "Each method runs inside the same cooperative controller on simulated arms (`ldbench simulate`). The plant "
        "is one Pinocchio model of both arms and the box, each grasp a rigid 6-D constraint (constrained dynamics, "
        "classical Runge-Kutta at the control rate with the torques held between samples, the state projected "
        "back onto the constraints when it drifts off by more than 1e-12). The controller commands the box's acceleration with a PD "
        "law on its pose (orientation error on SO(3)), turns it into the object wrench Y with its own payload "
        "model, asks the method for f, and sends tau_i = D_i qdd_i + C_i + J_i^T f_i with qdd_i of the commanded "
        "box motion; each drive saturates at its effort limit. Realised wrenches are the constraint forces, in "
        "the suite's convention.")]
    blocks.append(Para(
        "Internal loading is graded on the realised wrenches with the true payload, in two definitions: **ns** "
        "the non-squeezing internal part of Erhart and Hirche (f - f_m, f_m = M* L^T (L M* L^T)^-1 Y), **vs** the "
        "paper's eps = M f at c1 = 1/2 (the virtual stick); the *internal error* is that of the realised wrench "
        "minus the desired one (the method's answer, with the scenario's squeeze reference in place of its "
        "squeeze), force and torque parts apart; the *squeeze error* is the realised squeeze minus the desired. "
        "Solve times are single calls inside the loop (one sample per step), not the calibrated timing of the "
        "benchmark."))
    info_rows = [[code(s), _scenario_text(meta.get("scenarios", {}).get(s, {})),
                  str(int(summary[summary["scenario"] == s]["steps"].max()))] for s in scenarios]
    blocks.append(Table(["scenario", "what", "steps"], info_rows, [False, False, True]))
    exact = {s for s in scenarios if _exact_model(meta.get("scenarios", {}).get(s, {}))}
    checks = summary[(summary["saturated"] == 0) & summary["scenario"].isin(exact)]
    text = ""
    if len(checks):
        text = (f"Checks. Over the {len(checks)} episodes with the exact payload model and no saturated step, the "
                f"realised wrenches differ from the commanded ones by at most {fmt(checks['wrench_err_force'].max())} "
                f"N and {fmt(checks['wrench_err_torque'].max())} N·m. ")
    blocks.append(Para(
        f"{text}Over all episodes the state drifts off the grasp constraints by at most "
        f"{fmt(summary['drift_pos'].max())} m and {fmt(summary['drift_rot'].max())} rad before it is projected back, "
        f"and the realised wrenches meet the true box's equations of motion to {fmt(summary['res_force'].max())} N "
        f"and {fmt(summary['res_torque'].max())} N·m."))
    for scenario in scenarios:
        rows = frame[frame["scenario"] == scenario]
        keys = sorted(rows["method_key"].unique())
        blocks.append(Heading(f"Scenario {scenario}"))
        blocks.append(_figure(ctx, scenario, rows, keys))
        table = summary[summary["scenario"] == scenario].sort_values("method_key")
        header = ["method", *[label for _, label, _ in TABLE]]
        body = [[code(r["method_key"]), *[f(r[c]) for c, _, f in TABLE]] for _, r in table.iterrows()]
        blocks.append(Table(header, body, [False] + [True] * len(TABLE)))
    findings = _findings(summary, meta)
    if findings:
        blocks.append(Heading("Read off this run"))
        blocks.append(Bullets(findings))
    return Section("closed-loop", "Closed loop", blocks)


def _findings(summary, meta: dict) -> list[str]:
    """Saturation per scenario, and what the internal-loading loop did where the run has a scenario both
    without and with it (the same scenario key but for ``loop``)."""
    out = []
    for scenario, g in summary.groupby("scenario", sort=False):
        sat = g[g["saturated"] > 0].sort_values("saturated", ascending=False)
        if len(sat):
            parts = ", ".join(f"`{r.method_key}` {pct(r.saturated)} %" for r in sat.itertuples())
            clean = g[g["saturated"] == 0]
            tail = (f"; the others never saturate, largest position error {fmt(clean['pos_max'].max())} m against "
                    f"{fmt(sat['pos_max'].max())} m") if len(clean) else ""
            out.append(f"`{scenario}`: saturated steps {parts}{tail}.")
    info = meta.get("scenarios", {})
    for key, described in info.items():
        if not described.get("loop") or key not in set(summary["scenario"]):
            continue
        base = [k for k, d in info.items() if k in set(summary["scenario"]) and not d.get("loop")
                and d.get("name") == described.get("name")
                and {o: v for o, v in d.get("options", {}).items() if o != "loop"}
                == {o: v for o, v in described.get("options", {}).items() if o != "loop"}]
        if not base:
            continue
        on = summary[(summary["scenario"] == key) & (summary["saturated"] == 0)].set_index("method_key")
        off = summary[(summary["scenario"] == base[0]) & (summary["saturated"] == 0)].set_index("method_key")
        common = on.index.intersection(off.index)
        if not len(common):
            continue
        ratio = {d: float(np.median(on.loc[common, f"{d}_force_rms"] / off.loc[common, f"{d}_force_rms"]))
                 for d in ("ns", "vs")}
        out.append(f"The internal-loading loop (`{described.get('definition')}`) of `{key}` against `{base[0]}`, "
                   f"median over the {len(common)} methods that never saturate in either: the RMS internal force error "
                   f"is multiplied by {fmt(ratio['ns'])} in the non-squeezing definition (ns) and by "
                   f"{fmt(ratio['vs'])} in the virtual stick's (vs).")
    return out


def findings(ctx: Context) -> list[Finding]:
    """Tracking error over every closed-loop episode, and which methods saturate a drive where."""
    frame = ctx.run.simulation
    if frame is None or frame.empty:
        return []
    summary = closed_loop_summary(frame)
    scenarios = list(dict.fromkeys(summary["scenario"]))
    keys = sorted(summary["method_key"].unique())
    best = summary.loc[summary["pos_rms"].idxmin()]
    worst = summary.loc[summary["pos_rms"].idxmax()]
    text = (f"In closed loop ({len(keys)} methods on {len(scenarios)} scenario{'s' if len(scenarios) != 1 else ''}), "
            f"the RMS position error of the box ranges from {fmt(best['pos_rms'])} m (`{best['method_key']}` on "
            f"`{best['scenario']}`) to {fmt(worst['pos_rms'])} m (`{worst['method_key']}` on `{worst['scenario']}`)")
    sat = summary[summary["saturated"] > 0]
    if len(sat):
        top = sat.loc[sat["saturated"].idxmax()]
        text += (f"; {sat['method_key'].nunique()} of {len(keys)} methods saturate a drive somewhere, most "
                 f"`{top['method_key']}` on {pct(top['saturated'])} % of the steps of `{top['scenario']}`")
    else:
        text += "; no method saturates a drive"
    return [Finding(text + ".", "closed-loop")]
