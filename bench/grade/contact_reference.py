"""The exact conic reference of a contact grasp (DESIGN section 5): the friction cones as second-order cones.

With contacts the reference problem is ``argmin 1/2 f^T diag(w) f`` under ``L f = Y``, every limit row of
``certificate.limit_rows`` and the exact friction cones ``|(f_x, f_y)| <= mu f_z`` of each contact (Boyd &
Wegbreit 2007: the force optimisation problem is a second-order cone program): a strictly convex SOCP.
It is solved by two independent interior-point and first-order conic solvers through their own APIs,
clarabel and SCS, on one conic form built here (``A x + s = b``, s in zero x nonnegative x second-order
cones), not through cvxpy (which ``qp-cvxpy`` uses). Each answer (clarabel: status Solved, or
AlmostSolved: the status is a claim, the certificate decides) is polished by Newton steps on its active
set (``polish``) and checked by ``certificate.check_kkt``, computed from the answer alone; the kept answer
is clarabel's if it passes, else SCS's; two answers that both pass must agree to ``SCS_AGREE_TOL`` = 1e-6
(a cross-check of the formulation; the last digits are what the KKT certificate vouches for), and an
answer that fails is merely inaccurate (``note`` records it). Clarabel's own answers
are not always certifiable: on some patch instances they stop 1e-7 inside a cone with the active set
unresolved (stationarity 8e-4), where SCS's converge. Within about 1e-6 of a
friction threshold SCS does not converge in ``SCS_MAX_ITERS`` iterations (``slip`` at mu = (1 +- 1e-6)
mu*: "solved (inaccurate - reached max_iters)", on the infeasible side with a point that breaks a bound
by 3e-5 N); there the optimum rests on clarabel and the KKT certificate alone, and ``note`` says so. An
SCS answer that converges and disagrees, or an infeasibility claim against a certified optimum, flags
the instance.

Infeasibility: clarabel must report it and the conic phase one, ``min t`` with every row relaxed by
``scale_j t`` and every cone by ``force t`` (force = max(1 N, |Y_F|inf)), must be above
``INFEASIBLE_MARGIN`` by both solvers (SCS's phase one converges where its solve of the instance does
not). ``grip_min`` is the least total normal force ``min (f_z,1 + f_z,2)`` under the same constraints (an
SOCP with a linear cost), kept when the two solvers agree to 1e-6 relative (or clarabel alone when SCS
does not converge).
"""

from __future__ import annotations

import numpy as np

from ldbench import problems

from .certificate import INFEASIBLE_MARGIN, Rows, _kkt, native_stdout_silenced

SOLVERS = ("clarabel", "scs")
CLARABEL_TOL = 1e-12       # tol_gap_abs, tol_gap_rel, tol_feas
SCS_AGREE_TOL = 1e-6       # |f_clarabel - f_scs|inf / |f|inf: SCS (first order) reaches about 1e-7 here
SCS_EPS = 1e-11            # eps_abs, eps_rel
SCS_MAX_ITERS = 200000
GRIP_AGREE = 1e-6          # relative agreement of the two solvers' grip_min


def _conic_form(L: np.ndarray, Y: np.ndarray, rows: Rows, extra_column: np.ndarray | None = None):
    """``A x + s = b``: zero cone (L f = Y and rows with lower == upper), nonnegative cone (finite sides of
    the other rows), one second-order cone per friction cone. ``extra_column`` (the force scale, (1,))
    adds the phase one's variable t: every finite side of a row (rows with lower == upper as two sides)
    relaxed by ``scale_j t``, every cone by ``force t``."""
    eq = rows.equal if extra_column is None else np.zeros(len(rows.lower), dtype=bool)
    up, lo = np.isfinite(rows.upper) & ~eq, np.isfinite(rows.lower) & ~eq
    A = [L, rows.G[eq], rows.G[up], -rows.G[lo], *[-C for C in rows.cones]]
    b = [Y, rows.lower[eq], rows.upper[up], -rows.lower[lo], *[np.zeros(3) for _ in rows.cones]]
    A = np.vstack(A)
    sizes = {"zero": 6 + int(eq.sum()), "nonneg": int(up.sum() + lo.sum()), "soc": len(rows.cones)}
    if extra_column is not None:
        s = rows.scale
        t = np.concatenate([np.zeros(sizes["zero"]), -s[up], -s[lo],
                            *[np.array([-extra_column[0], 0.0, 0.0]) for _ in rows.cones]])
        A = np.hstack([A, t[:, None]])
    return A, np.concatenate(b), sizes


def _solve(P, q, A, b, sizes, solver: str, nonneg_extra: int = 0) -> tuple[str, np.ndarray | None]:
    """One conic program ``min 1/2 x^T P x + q^T x, A x + s = b, s in K`` with ``solver``; (status, x)."""
    import scipy.sparse as sp

    n_nonneg = sizes["nonneg"] + nonneg_extra
    if solver == "clarabel":
        import clarabel

        cones = [clarabel.ZeroConeT(sizes["zero"])]
        if n_nonneg:
            cones.append(clarabel.NonnegativeConeT(n_nonneg))
        cones += [clarabel.SecondOrderConeT(3) for _ in range(sizes["soc"])]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = CLARABEL_TOL
        settings.tol_ktratio = 1e-10
        sol = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(P)).tocsc(), q, sp.csc_matrix(A), b, cones,
                                     settings).solve()
        status = str(sol.status)
        if status in ("Solved", "AlmostSolved"):  # a candidate either way: the certificate decides
            return "optimal", np.array(sol.x)
        return ("infeasible" if status == "PrimalInfeasible" else f"clarabel {status}"), None
    if solver == "scs":
        import scs

        data = {"P": sp.triu(sp.csc_matrix(P)).tocsc(), "A": sp.csc_matrix(A), "b": b, "c": q}
        cone = {"z": sizes["zero"], "l": n_nonneg, "q": [3] * sizes["soc"]}
        with native_stdout_silenced():  # SCS prints some outcomes from C even with verbose=False
            out = scs.SCS(data, cone, eps_abs=SCS_EPS, eps_rel=SCS_EPS, max_iters=SCS_MAX_ITERS,
                          verbose=False).solve()
        status = str(out["info"]["status"])
        if status == "solved":
            return "optimal", np.array(out["x"])
        return ("infeasible" if status == "infeasible" else f"scs {status}"), None
    raise ValueError(f"solver: {solver!r} is unknown; accepted: {', '.join(SOLVERS)}")


def polish(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows, f: np.ndarray, steps: int = 3) -> np.ndarray:
    """Newton steps on the KKT equations of an active set guessed at ``f`` (those rows as equalities, those
    cones as ``|A[1:] f| = A[0] f``): an interior-point answer lies up to about 1e-7 inside the boundary, and
    its stationarity then misses the certificate's 1e-8. The guess is the rows and cones within a relative
    slack of ``1e-9``, then of ``1e-6``; the first polished point that passes the KKT conditions is
    returned, else ``f``. The certificate is computed afresh from whatever is kept."""
    start = _kkt(w, L, Y, rows, f)
    if start.ok:
        return f
    tiny = np.finfo(float).tiny
    g = rows.G @ f
    size = np.maximum(np.abs(rows.G) @ np.abs(f), tiny)
    up = (rows.upper - g) / np.maximum(size, np.where(np.isfinite(rows.upper), np.abs(rows.upper), 0.0))
    lo = (g - rows.lower) / np.maximum(size, np.where(np.isfinite(rows.lower), np.abs(rows.lower), 0.0))
    a = rows.cones @ f
    s = np.hypot(a[:, 1], a[:, 2])
    cone_slack = (a[:, 0] - s) / np.maximum((np.abs(rows.cones) @ np.abs(f)).max(axis=1, initial=0.0), tiny)
    for tol in (1e-9, 1e-6):
        at_up, at_lo = (up <= tol) & ~rows.equal, (lo <= tol) & ~rows.equal
        cones_on = (cone_slack <= tol) & (s > 1e-9 * np.maximum(np.abs(a[:, 0]), 1.0))  # not at the apex
        x = _newton(w, L, Y, rows, f, at_up, at_lo, cones_on, steps)
        if x is not None and _kkt(w, L, Y, rows, x).ok:
            return x
    return f


def _newton(w, L, Y, rows: Rows, f, at_up, at_lo, cones_on, steps: int) -> np.ndarray | None:
    E = np.vstack([L, rows.G[rows.equal | at_up | at_lo]])
    on = rows.equal | at_up | at_lo
    e = np.concatenate([Y, np.where(at_up[on], rows.upper[on], rows.lower[on])])
    C = rows.cones[cones_on]
    k, c = len(E), len(C)
    x = f.copy()
    dual = np.zeros(k + c)
    for it in range(steps + 1):
        v = C @ x
        norm = np.hypot(v[:, 1], v[:, 2])
        grads = np.array([A[1:].T @ (vi[1:] / ni) - A[0] for A, vi, ni in zip(C, v, norm)]).reshape(c, 12)
        if it == 0:  # the multipliers of the start, by least squares
            dual = np.linalg.lstsq(np.vstack([E, grads]).T, -w * x, rcond=None)[0]
        hess = np.diag(w)
        for A, vi, ni, lam in zip(C, v, norm, dual[k:]):
            u = vi[1:] / ni
            hess = hess + lam * A[1:].T @ ((np.eye(2) - np.outer(u, u)) / ni) @ A[1:]
        residual = np.concatenate([w * x + E.T @ dual[:k] + grads.T @ dual[k:], E @ x - e, norm - v[:, 0]])
        if it == steps:
            break
        J = np.block([[hess, E.T, grads.T], [E, np.zeros((k, k + c))], [grads, np.zeros((c, k + c))]])
        step = np.linalg.lstsq(J, -residual, rcond=None)[0]
        x, dual = x + step[:12], dual + step[12:]
    return x if np.isfinite(x).all() else None


def socp(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows, solver: str) -> tuple[str, np.ndarray | None]:
    """The reference SOCP (module docstring) with ``solver``: ("optimal", f), ("infeasible", None) or
    (the solver's own status, None)."""
    A, b, sizes = _conic_form(L, Y, rows)
    return _solve(np.diag(w), np.zeros(12), A, b, sizes, solver)


def conic_phase_one(p: problems.LoadProblem, L: np.ndarray, Y: np.ndarray, rows: Rows, solver: str) -> float:
    """``min t >= 0`` with every inequality row relaxed by ``scale_j t`` and every cone by ``force t``
    (``|(f_x, f_y)| <= mu f_z + force t``, force = max(1 N, |Y_F|inf)); NaN if the solver fails."""
    force = max(1.0, float(np.abs(Y[:3]).max()))
    A, b, sizes = _conic_form(L, Y, rows, extra_column=np.array([force]))
    A = np.vstack([A[:sizes["zero"] + sizes["nonneg"]], np.eye(13)[12:] * -1.0, A[sizes["zero"] + sizes["nonneg"]:]])
    b = np.concatenate([b[:sizes["zero"] + sizes["nonneg"]], np.zeros(1), b[sizes["zero"] + sizes["nonneg"]:]])
    q = np.zeros(13)
    q[12] = 1.0
    status, x = _solve(np.zeros((13, 13)), q, A, b, sizes, solver, nonneg_extra=1)
    return max(float(x[12]), 0.0) if status == "optimal" else float("nan")  # primal t: see conic_phase_one


def grip_min(p: problems.LoadProblem, L: np.ndarray, Y: np.ndarray, rows: Rows) -> float:
    """The least total normal force ``f_z,1 + f_z,2`` that holds ``p`` under all its limits (exact cones),
    by both solvers; NaN when they fail or disagree by more than ``GRIP_AGREE``."""
    q = np.zeros(12)
    for i, c in enumerate(p.contacts):
        q[6 * i:6 * i + 3] = c.normal
    A, b, sizes = _conic_form(L, Y, rows)
    values = []
    for solver in SOLVERS:
        status, x = _solve(np.zeros((12, 12)), q, A, b, sizes, solver)
        values.append(float(q @ x) if status == "optimal" else np.nan)
    a, c = values
    if np.isnan(c):
        return a
    return a if abs(a - c) <= GRIP_AGREE * max(abs(a), 1.0) else float("nan")


def solve_exact(p: problems.LoadProblem, w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows) -> dict:
    """The exact conic reference of one contact instance: verdict, f and its KKT residuals, the solvers'
    gap, the phase-one margin, ``grip_min``, a note when flagged, and the active rows and cones."""
    out = {"verdict": "flagged", "f": np.full(12, np.nan), "primal": np.nan, "stationarity": np.nan,
           "complementarity": np.nan, "solver_gap": np.nan, "margin": np.nan, "note": "", "grip_min": np.nan,
           "active_bounds": np.zeros(12, bool), "active_joint": False, "active_contact": False}
    (status_a, fa), (status_b, fb) = (socp(w, L, Y, rows, s) for s in SOLVERS)
    if fa is not None or fb is not None:
        answers = {name: polish(w, L, Y, rows, x) for name, x in zip(SOLVERS, (fa, fb)) if x is not None}
        kkts = {name: _kkt(w, L, Y, rows, x) for name, x in answers.items()}
        certified = [name for name in SOLVERS if name in kkts and kkts[name].ok]
        kept = certified[0] if certified else next(iter(answers))
        f, ka = answers[kept], kkts[kept]
        out.update(f=f, primal=ka.primal, stationarity=ka.stationarity, complementarity=ka.complementarity)
        problems_found = [] if certified else [f"{name}: {k.failures()}" for name, k in kkts.items()]
        if len(answers) == 2:
            gap = float(np.abs(answers["clarabel"] - answers["scs"]).max() / max(np.abs(f).max(), np.finfo(float).tiny))
            out["solver_gap"] = gap
            if len(certified) == 2:  # an answer that fails the certificate is merely inaccurate
                problems_found.append(f"solvers disagree by {gap:.3g}" if gap > SCS_AGREE_TOL else "")
        elif "infeasible" in (status_a, status_b):
            problems_found.append(f"clarabel: {status_a}; scs: {status_b}")
        note = "; ".join(s for s in problems_found if s)
        if note:
            out.update(f=np.full(12, np.nan), note=note)
            return out
        if len(answers) == 1:
            other = status_b if kept == "clarabel" else status_a
            out["note"] = f"{other} (did not converge): certified by {kept} and the KKT conditions alone"
        elif len(certified) == 1:
            other = "scs" if kept == "clarabel" else "clarabel"
            out["note"] = (f"{other}'s answer fails the KKT conditions ({kkts[other].failures()}) and lies "
                           f"{gap:.3g} from {kept}'s, which passes")
        active = ka.active_lower | ka.active_upper
        n_fixed = 12 + rows.n_joint
        out.update(verdict="optimal", active_bounds=active[:12], active_joint=bool(active[12:n_fixed].any()),
                   active_contact=bool(active[n_fixed:][~rows.equal[n_fixed:]].any() or ka.active_cone.any()),
                   grip_min=grip_min(p, L, Y, rows))
        return out
    if status_a == "infeasible" and fb is None:  # SCS infeasible too, or not converged: the phase ones decide
        margins = [conic_phase_one(p, L, Y, rows, s) for s in SOLVERS]
        out["margin"] = min(margins)
        if min(margins) > INFEASIBLE_MARGIN:
            out["verdict"] = "infeasible"
        else:
            out["note"] = f"both solvers report infeasible but the conic phase one gives {margins}"
        return out
    out["note"] = f"clarabel: {status_a}; scs: {status_b}"
    return out
