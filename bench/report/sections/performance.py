"""Section "Performance profiles" (Dolan-Moré profiles of time and accuracy)."""

from __future__ import annotations

import numpy as np

from ldbench.bench.report import figures as figs
from ldbench.bench.report import profiles
from ldbench.bench.report.document import Para, Section, num
from ldbench.bench.report.sections.context import Context
from ldbench.bench.report.stats import (
    GAP_TIE,
    RESIDUAL_LIMIT,
    ProfileData,
    accuracy_profile,
    group_label,
    group_line_label,
    identical_groups,
    share_sets,
    swept_sets,
    time_profile,
)


def _profile_panel(data: ProfileData, title: str, xlabel: str, groups: list[list[str]] = ()) -> figs.Panel:
    """One profile panel; each group of configurations with identical answers is one line (accuracy)."""
    finite = data.ratios[np.isfinite(data.ratios)]
    top = max(2.0, float(finite.max()) * 1.5) if finite.size else 2.0
    taus = np.unique(np.concatenate([[1.0], finite, [top]]))
    rho = profiles.profile(data.ratios, taus)
    drawn = {g[0]: g for g in groups}
    hidden = {k for g in groups for k in g[1:]}
    series = [figs.Series(taus, 100.0 * rho[:, j], key=k, step=True,
                          label=group_line_label(drawn[k]) if k in drawn else None)
              for j, k in enumerate(data.keys) if k not in hidden]
    return figs.Panel(title, xlabel, "instances within the factor (%)", series, xlog=top > 10, ylog=False, ylim=(-2, 102))


def section_profiles(ctx: Context) -> Section | None:
    blocks: list = [Para(
        "How to read: a curve gives, for each factor tau on the x axis, the share of instances on which the "
        "method was within tau times the best method on that instance; its height at tau = 1 is the share of "
        "instances where it was the best, its height at the right edge the share it answered at all, so a curve "
        "higher and further to the left is better (Dolan & Moré 2002). Failures count as infinitely slow (or "
        f"inaccurate): for time, an answer that is not honest or breaks a limit of its instance; for accuracy, an answer that is not `solved`, "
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
        groups: list[list[str]] = []
        if tp is not None:
            panels.append(_profile_panel(tp, f"{name}: solve time ({tp.instances} instances)", "time ratio to the fastest, tau (-)"))
        if ap is not None:
            groups = identical_groups(rows)
            panels.append(_profile_panel(ap, f"{name}: accuracy ({ap.instances} instances)",
                                         "|ref_gap| ratio to the best, tau (-)", groups))
        if not panels:
            continue
        made = True
        fig = figs.line_panels(panels, ctx.palette, ncols=2, panel_size=(3.6, 2.4))
        caption = f"Performance profiles on {name}: solve time and accuracy (|ref_gap|)."
        if ap is not None and groups:
            caption += " In the accuracy panel one line stands for each group of identical answers:" + "".join(
                f" {group_label(g)} ({', '.join(f'`{k}`' for k in g)})." for g in groups)
        if tp is not None and not tp.measured:
            caption += (" This run recorded only each method's median solve time, so the time profile charges every "
                        "instance that median: it separates methods and failures, not the spread over instances.")
        blocks.append(ctx.figure(fig, f"profile-{name}", caption))
    return Section("profiles", "Performance profiles", blocks) if made else None
