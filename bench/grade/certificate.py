"""The certificate behind the reference optimum (DESIGN section 5): every limit of an instance as constraint
rows (and, on contact grasps, second-order cones), the KKT conditions of a candidate optimum computed from
the candidate alone, the two exact dual active-set solvers and the phase-one LP.

The rows are built here from the instance itself, not with the methods' code (``methods.qp_common``,
``methods.contacts``), so that a mistake in the methods' formulation shows up as a disagreement instead of
being graded as correct. The contact rows are Caron, Pham & Nakamura's matrix U (ICRA 2015, Proposition 2)
applied to the wrench in the contact frame, ``U blockdiag(R, R) f_i`` (R the rows t1, t2, n of
``Contact.frame``), with rows 1-4 (the four-sided pyramid on the resultant) replaced by the exact Coulomb
cone, or by the inscribed pyramid with ``facets`` sides for the pyramid reference.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass, field

import numpy as np

from ldbench import problems

# Tolerances of the certificate; every residual is relative (see check_kkt for the scales).
PRIMAL_TOL = 1e-9          # residual of L f = Y and excess over every limit
STATIONARITY_TOL = 1e-8    # |W f + L^T nu + G^T mu|_inf
COMPLEMENTARITY_TOL = 1e-9  # max_j |mu_j| slack_j
AGREE_TOL = 1e-8           # |f_daqp - f_quadprog|_inf / |f|_inf
ACTIVE_TOL = 1e-9          # a row is active when its slack is at most this (relative)
CANDIDATE_TOL = 1e-6       # rows this close to a limit may carry a multiplier in check_kkt
INFEASIBLE_MARGIN = 1e-9   # least scaled violation (phase one) that certifies infeasibility
APEX_DIRECTIONS = 32       # generators of the dual cone tried at a cone's apex (check_kkt)


# ----------------------------------------------------------------------------------------------------
# The constraint rows and the KKT check

@dataclass(frozen=True)
class Rows:
    """``lower <= G f <= upper`` for the 12 bounds on f, (with arms) the joint-torque rows and (with contacts)
    the contact rows; ``cones`` (c, 3, 12): second-order cones ``|A[1:] f| <= A[0] f`` (the exact friction
    cones; none in a pyramid or rigid-grasp instance)."""

    G: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n_joint: int
    cones: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 12)))

    @property
    def limited(self) -> np.ndarray:
        return np.isfinite(self.lower) | np.isfinite(self.upper)

    @property
    def equal(self) -> np.ndarray:
        return np.isfinite(self.lower) & (self.lower == self.upper)

    @property
    def scale(self) -> np.ndarray:
        """Largest finite |limit| of each row (where that is 0 or the row is unlimited: the length of the
        row times the force scale 1 N, i.e. |G_j|)."""
        lo = np.where(np.isfinite(self.lower), np.abs(self.lower), 0.0)
        hi = np.where(np.isfinite(self.upper), np.abs(self.upper), 0.0)
        s = np.maximum(lo, hi)
        return np.where(s > 0, s, np.where(np.arange(len(s)) < 12 + self.n_joint, 1.0,
                                           np.linalg.norm(self.G, axis=1)))


def caron_rows(mu: float, X: float, Y: float) -> np.ndarray:
    """Rows 5-16 of Caron et al.'s U (ICRA 2015, Proposition 2) on the contact-frame wrench
    (f_x, f_y, f_z, tau_x, tau_y, tau_z): ``U w <= 0`` is the centre of pressure in the X x Y half-size
    rectangle (rows 5-8) and the yaw-torque bounds (rows 9-16)."""
    s = (X + Y) * mu
    return np.array([
        [0, 0, -Y, -1, 0, 0], [0, 0, -Y, +1, 0, 0], [0, 0, -X, 0, -1, 0], [0, 0, -X, 0, +1, 0],
        [-Y, -X, -s, +mu, +mu, -1], [-Y, +X, -s, +mu, -mu, -1], [+Y, -X, -s, -mu, +mu, -1], [+Y, +X, -s, -mu, -mu, -1],
        [+Y, +X, -s, +mu, +mu, +1], [+Y, -X, -s, +mu, -mu, +1], [-Y, +X, -s, -mu, +mu, +1], [-Y, -X, -s, -mu, -mu, +1],
    ], dtype=float)


def contact_rows(p: problems.LoadProblem, facets: int | None = None) -> tuple[np.ndarray, ...]:
    """The contact conditions of ``p`` as rows ``(G, lower, upper)`` on f and cones (c, 3, 12): the exact
    friction cones (``facets`` None) or the rows of the inscribed pyramids with ``facets`` sides."""
    G, lo, cones = [], [], []
    for i, c in enumerate(p.contacts):
        R6 = np.zeros((6, 12))
        R6[:3, 6 * i:6 * i + 3] = c.frame
        R6[3:, 6 * i + 3:6 * i + 6] = c.frame
        if facets is None:
            cones.append(np.vstack([c.mu * R6[2], R6[0], R6[1]]))  # |(f_x, f_y)| <= mu f_z
        else:
            m = int(facets)
            phi = (2 * np.arange(m) + 1) * math.pi / m  # facet normals midway between the vertices 2 pi k / m
            facet = np.column_stack([np.cos(phi), np.sin(phi), np.full(m, -c.mu * math.cos(math.pi / m))])
            G.append(facet @ R6[:3])
            lo.append(np.full(m, -np.inf))
        if c.is_point:
            G.append(R6[3:])          # n_i = 0
            lo.append(np.zeros(3))
        else:
            U = caron_rows(c.mu, c.half_x, c.half_y)
            G.append(U @ R6)
            lo.append(np.full(len(U), -np.inf))
    G = np.vstack(G) if G else np.zeros((0, 12))
    lower = np.concatenate(lo) if lo else np.zeros(0)
    return G, lower, np.zeros(len(lower)), np.array(cones).reshape(-1, 3, 12)


def limit_rows(p: problems.LoadProblem, torque_limits: bool = True, facets: int | None = None) -> Rows:
    """Every limit of instance ``p`` as rows; joint rows ``tau_i = bias_i + J_i^T f_i`` (eq. 1) with arms;
    with contacts the rows and cones of ``contact_rows`` (the exact cones, or the pyramids with ``facets``)."""
    G = [np.eye(12)]
    lo, hi = [np.asarray(p.lower)], [np.asarray(p.upper)]
    n_joint = 0
    if torque_limits and p.arms is not None:
        a = p.arms
        for i, (J, bias, tau) in enumerate(((a.J1, a.bias1, a.tau_max1), (a.J2, a.bias2, a.tau_max2))):
            block = np.zeros((J.shape[1], 12))
            block[:, 6 * i:6 * i + 6] = J.T
            G.append(block)
            lo.append(-tau - bias)
            hi.append(tau - bias)
            n_joint += J.shape[1]
    cones = np.zeros((0, 3, 12))
    if p.contacts is not None:
        Gc, lc, hc, cones = contact_rows(p, facets)
        G.append(Gc)
        lo.append(lc)
        hi.append(hc)
    return Rows(np.vstack(G), np.concatenate(lo), np.concatenate(hi), n_joint, cones)


@dataclass(frozen=True)
class KKT:
    """The KKT residuals of a candidate optimum (all scaled, see the tolerances above)."""

    primal: float           # max of the scaled residual of L f = Y and the scaled excess over a limit
    stationarity: float
    complementarity: float
    active_lower: np.ndarray  # (m,) rows at their lower limit (ACTIVE_TOL)
    active_upper: np.ndarray  # (m,) rows at their upper limit
    multipliers: np.ndarray   # (m,) mu of each row: > 0 pushes at the upper limit, < 0 at the lower one
    active_cone: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))  # (c,) cones on their boundary

    @property
    def ok(self) -> bool:
        return (self.primal <= PRIMAL_TOL and self.stationarity <= STATIONARITY_TOL
                and self.complementarity <= COMPLEMENTARITY_TOL)

    def failures(self) -> str:
        parts = []
        if not self.primal <= PRIMAL_TOL:
            parts.append(f"primal {self.primal:.3g} > {PRIMAL_TOL:g}")
        if not self.stationarity <= STATIONARITY_TOL:
            parts.append(f"stationarity {self.stationarity:.3g} > {STATIONARITY_TOL:g}")
        if not self.complementarity <= COMPLEMENTARITY_TOL:
            parts.append(f"complementarity {self.complementarity:.3g} > {COMPLEMENTARITY_TOL:g}")
        return ", ".join(parts)


def check_kkt(p: problems.LoadProblem, f, *, weights=None, torque_limits: bool = True, facets: int | None = None) -> KKT:
    """The KKT conditions of the reference QP at ``f``, with multipliers estimated from f alone.

    The multipliers ``nu`` (of L f = Y) and ``mu`` (of the rows within ``CANDIDATE_TOL`` of a limit, sign
    fixed by the side) minimise the stationarity residual ``|W f + L^T nu + G^T mu|`` (bounded least
    squares, so dual feasibility holds by construction); complementarity is the largest ``|mu_j| slack_j``.
    ``weights`` defaults to the instance's weights.

    Every residual is relative to the size of the terms it sums, so the check does not depend on the
    units (mm instead of m, weights of 1e-12) or on long lever arms: the residual of ``L f = Y`` (force and
    torque parts) over ``max(|Y|, |L| |f|)`` of that part, a row's excess and slack over
    ``max(|limit|, |G_j| |f|, |G_j|_inf |f|_inf)``, stationarity over the largest
    ``|W f|_i + (|[L^T G^T]| |(nu, mu)|)_i``, complementarity over ``f^T W f``.

    A friction cone ``h(f) = |A[1:] f| - A[0] f <= 0`` within ``CANDIDATE_TOL`` of its boundary takes a
    multiplier lambda >= 0 on its gradient ``A[1:]^T s / |s| - A[0]`` (s = A[1:] f); at the apex (s = 0, the
    hand carries nothing) the dual cone is tried through ``APEX_DIRECTIONS`` generators, an inner
    approximation, so a pass is still a proof. ``facets`` checks the pyramid reference instead.
    """
    w = np.asarray(p.weights if weights is None else weights, dtype=float)
    return _kkt(w, np.asarray(p.L), np.asarray(p.Y), limit_rows(p, torque_limits, facets), np.asarray(f, dtype=float))


def _cone_terms(cones: np.ndarray, f: np.ndarray) -> tuple[list, list, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per cone: its candidate gradient columns and their owner, slack, unit, excess and boundary flag."""
    tiny = np.finfo(float).tiny
    cols, owner = [], []
    a = cones @ f                                   # (c, 3): (mu f_z, f_x, f_y)
    s = np.hypot(a[:, 1], a[:, 2])
    unit = np.maximum((np.abs(cones) @ np.abs(f)).max(axis=1), tiny)
    slack = a[:, 0] - s
    theta = 2 * np.pi * np.arange(APEX_DIRECTIONS) / APEX_DIRECTIONS
    for j, A in enumerate(cones):
        if slack[j] > CANDIDATE_TOL * unit[j]:
            continue
        if s[j] > CANDIDATE_TOL * unit[j]:
            cols.append(A[1:].T @ (a[j, 1:] / s[j]) - A[0])
            owner.append(j)
        else:  # the apex: generators (1, -u) of the dual cone
            for t in theta:
                cols.append(np.cos(t) * A[1] + np.sin(t) * A[2] - A[0])
                owner.append(j)
    return cols, owner, slack, unit, np.maximum(-slack / unit, 0.0), slack <= ACTIVE_TOL * unit


def _kkt(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows, f: np.ndarray) -> KKT:
    from scipy.optimize import lsq_linear

    tiny = np.finfo(float).tiny
    if not np.isfinite(f).all():
        m = rows.G.shape[0]
        return KKT(np.inf, np.inf, np.inf, np.zeros(m, bool), np.zeros(m, bool), np.full(m, np.nan))
    r = np.abs(L @ f - Y)
    size = np.maximum(np.abs(Y), np.abs(L) @ np.abs(f))
    residual = max(r[:3].max() / max(size[:3].max(), tiny), r[3:].max() / max(size[3:].max(), tiny))
    g = rows.G @ f
    up_slack = rows.upper - g   # >= 0 when feasible; inf where unlimited
    lo_slack = g - rows.lower
    row_size = np.maximum(np.abs(rows.G) @ np.abs(f), np.abs(rows.G).max(axis=1) * np.abs(f).max())
    unit_up = np.maximum(np.maximum(row_size, np.where(np.isfinite(rows.upper), np.abs(rows.upper), 0.0)), tiny)
    unit_lo = np.maximum(np.maximum(row_size, np.where(np.isfinite(rows.lower), np.abs(rows.lower), 0.0)), tiny)
    excess = np.maximum(np.maximum(-up_slack / unit_up, -lo_slack / unit_lo), 0.0)
    cone_cols, cone_owner, cone_slack, _, cone_excess, cone_active = _cone_terms(rows.cones, f)
    primal = max(residual, float(excess.max(initial=0.0)), float(cone_excess.max(initial=0.0)))

    grad = w * f
    cand_up = up_slack <= CANDIDATE_TOL * unit_up
    cand_lo = lo_slack <= CANDIDATE_TOL * unit_lo
    cols = np.hstack([L.T, rows.G[cand_up].T, -rows.G[cand_lo].T, np.array(cone_cols).reshape(-1, 12).T])
    n_up, n_lo, n_cone = int(cand_up.sum()), int(cand_lo.sum()), len(cone_cols)
    if n_up + n_lo + n_cone:
        lb = np.concatenate([np.full(6, -np.inf), np.zeros(n_up + n_lo + n_cone)])
        ub = np.full(6 + n_up + n_lo + n_cone, np.inf)
        y = lsq_linear(cols, -grad, bounds=(lb, ub), method="bvls", tol=1e-14, lsq_solver="exact").x
    else:  # no row near a limit: nu alone, by plain least squares
        y = np.linalg.lstsq(cols, -grad, rcond=None)[0]
    terms = np.abs(grad) + np.abs(cols) @ np.abs(y)
    stationarity = float(np.abs(grad + cols @ y).max() / max(terms.max(), tiny))
    mu = np.zeros(rows.G.shape[0])
    mu[cand_up] += y[6:6 + n_up]
    mu[cand_lo] -= y[6 + n_up:6 + n_up + n_lo]
    slack = np.where(mu > 0, up_slack, np.where(mu < 0, lo_slack, 0.0))
    comp = float((np.abs(mu) * np.abs(slack)).max(initial=0.0))
    lam = np.zeros(len(rows.cones))
    np.add.at(lam, np.asarray(cone_owner, dtype=int), y[6 + n_up + n_lo:])
    comp = max(comp, float((lam * np.abs(cone_slack)).max(initial=0.0))) / max(float(f @ (w * f)), tiny)
    return KKT(primal, stationarity, comp, lo_slack <= ACTIVE_TOL * unit_lo, up_slack <= ACTIVE_TOL * unit_up, mu,
               cone_active)


# ----------------------------------------------------------------------------------------------------
# The two exact solvers and the phase-one LP

def _solve_daqp(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows) -> tuple[str, np.ndarray | None]:
    import daqp

    H = np.ascontiguousarray(np.diag(w))
    A = np.ascontiguousarray(np.vstack([rows.G[12:], L]))
    upper = np.concatenate([np.where(np.isfinite(rows.upper), rows.upper, 1e30), Y])
    lower = np.concatenate([np.where(np.isfinite(rows.lower), rows.lower, -1e30), Y])
    sense = np.zeros(upper.size, dtype=np.intc)
    sense[-6:] = 5  # equality rows
    eq = np.flatnonzero(rows.equal)
    keep, consistent = independent_equalities(L, Y, rows.G[eq], rows.lower[eq])
    if not consistent:
        return "infeasible", None
    sense[eq[keep]] = 5
    dropped = np.setdiff1d(eq, eq[keep])  # implied by the others: no limit
    upper[dropped], lower[dropped] = 1e30, -1e30
    x, _, exitflag, _ = daqp.solve(H, np.zeros(12), A, upper, lower, sense, primal_tol=1e-12, iter_limit=10000)
    if exitflag >= 1:
        return "optimal", np.array(x)
    # -1: infeasible; -6: the equality rows (with limits lower == upper among them) are inconsistent.
    return ("infeasible" if exitflag in (-1, -6) else f"daqp exitflag {exitflag}"), None


def independent_equalities(L: np.ndarray, Y: np.ndarray, G: np.ndarray, g: np.ndarray,
                           tol: float = 1e-10) -> tuple[np.ndarray, bool]:
    """The rows of ``G f = g`` to keep beside ``L f = Y`` (a maximal set independent of L and of each other:
    QR with column pivoting on their components in the null space of L) and whether the rows left out hold
    wherever the kept ones do (False: the equalities are inconsistent).

    Two point contacts make ``L f = Y`` and ``n_i = 0`` dependent (rank 11 of 12: no moment about the line
    through the contacts). quadprog then stops with "constraints are inconsistent" on a consistent system
    (142 of the 250 point-contact instances of ``palms-random``), so the dependent rows are left out, for
    DAQP as well, after this check."""
    from scipy.linalg import null_space, qr

    if not len(G):
        return np.zeros(0, dtype=int), True
    P = G @ null_space(L)
    _, R, piv = qr(P.T, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    keep = np.sort(piv[:int((d > tol * max(d.max(initial=0.0), np.finfo(float).tiny)).sum())])
    E, e = np.vstack([L, G]), np.concatenate([Y, g])
    x = np.linalg.lstsq(np.vstack([L, G[keep]]), np.concatenate([Y, g[keep]]), rcond=None)[0]
    # each row's residual against the size of its terms (|E_j| |x|, |E_j|inf |x|inf, |e_j|): unit-free
    size = np.maximum(np.maximum(np.abs(e), np.abs(E) @ np.abs(x)), np.abs(E).max(axis=1) * np.abs(x).max())
    return keep, bool((np.abs(E @ x - e) <= tol * np.maximum(size, np.finfo(float).tiny)).all())


def _solve_quadprog(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows) -> tuple[str, np.ndarray | None]:
    import quadprog

    eq = rows.equal
    up, lo = np.isfinite(rows.upper) & ~eq, np.isfinite(rows.lower) & ~eq
    # C^T x >= b, L f = Y and the rows with lower == upper (dependent ones left out) as equalities first
    keep, consistent = independent_equalities(L, Y, rows.G[eq], rows.lower[eq])
    if not consistent:
        return "infeasible", None
    C = np.hstack([L.T, rows.G[eq][keep].T, -rows.G[up].T, rows.G[lo].T])
    b = np.concatenate([Y, rows.lower[eq][keep], -rows.upper[up], rows.lower[lo]])
    try:
        x = quadprog.solve_qp(np.diag(w), np.zeros(12), np.ascontiguousarray(C), b, 6 + len(keep))[0]
    except ValueError as exc:
        return ("infeasible" if "inconsistent" in str(exc) else f"quadprog: {exc}"), None
    return "optimal", np.array(x)


QUADPROG_TIME_LIMIT = 5.0  # s, for the guarded call (contact rows); a normal solve takes < 1 ms


def _quadprog_child(conn, args) -> None:  # pragma: no cover - runs in a forked child
    try:
        conn.send(_solve_quadprog(*args))
    finally:
        conn.close()


def solve_quadprog_guarded(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows,
                           time_limit: float = QUADPROG_TIME_LIMIT) -> tuple[str, np.ndarray | None]:
    """``_solve_quadprog`` in a forked child process stopped after ``time_limit`` seconds: on the degenerate
    vertices of friction pyramids and patch rows Goldfarb-Idnani can cycle, and quadprog then never returns
    (one instance of ``dual-ur5-palms`` at 50 Hz, rows in this module's order; tests/test_contacts.py)."""
    import multiprocessing

    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_quadprog_child, args=(send, (w, L, Y, rows)), daemon=True)
    child.start()
    send.close()
    try:
        if receive.poll(time_limit):
            return receive.recv()
        return f"quadprog: no answer in {time_limit:g} s (cycling)", None
    except EOFError:
        return "quadprog: the solver process ended without an answer", None
    finally:
        if child.is_alive():
            child.kill()
        child.join()
        receive.close()


def phase_one(p: problems.LoadProblem, torque_limits: bool = True, facets: int | None = None) -> float:
    """Least achievable scaled violation ``min_f max_j excess_j / scale_j`` subject to L f = Y (an LP, HiGHS);
    NaN if the LP solver fails. On contact instances the rows of the pyramids with ``facets`` sides (the
    exact cones need the conic phase one of ``contact_reference``)."""
    return phase_one_rows(limit_rows(p, torque_limits, facets), np.asarray(p.L), np.asarray(p.Y))


_HIGHS = {}


@contextlib.contextmanager
def native_stdout_silenced():
    """File descriptor 1 pointed at devnull for the block: solver libraries that print from C (the HiGHS
    banner, SCS's "could not determine problem status") would otherwise write into the run's terminal."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def _highs():
    """One HiGHS object per process, reused (making one costs about as much as solving the LP); its
    banner, written once to file descriptor 1 when the first object is made, is sent to devnull."""
    import highspy

    h = _HIGHS.get(os.getpid())
    if h is None:
        with native_stdout_silenced():
            h = highspy.Highs()
        for option, value in (("output_flag", False), ("presolve", "off"), ("solver", "simplex")):
            h.setOptionValue(option, value)  # presolve costs more than it saves on 13 columns
        _HIGHS.clear()
        _HIGHS[os.getpid()] = h
    return h


def phase_one_rows(rows: Rows, L: np.ndarray, Y: np.ndarray) -> float:
    """``phase_one`` over given rows: ``min t`` subject to ``L f = Y``, ``G_j f - scale_j t <= upper_j``,
    ``-G_j f - scale_j t <= -lower_j``, ``t >= 0``, solved by HiGHS through ``highspy`` (the solver
    behind scipy's ``linprog(method="highs")``, without its per-call overhead of a few ms)."""
    if len(rows.cones):
        raise ValueError("phase_one: an instance with friction cones needs a facets count (or the conic phase one)")
    s = rows.scale
    up, lo = np.isfinite(rows.upper), np.isfinite(rows.lower)
    if not (up.any() or lo.any()):
        return 0.0
    A = np.vstack([np.hstack([rows.G[up], -s[up, None]]), np.hstack([-rows.G[lo], -s[lo, None]]),
                   np.hstack([L, np.zeros((6, 1))])])
    At = A.T.reshape(-1)
    nonzero = np.flatnonzero(At)  # column-wise sparse form of A
    m = A.shape[0]
    return solve_phase_one(np.searchsorted(nonzero, np.arange(0, 13 * m, m)).astype(np.int32),
                           (nonzero % m).astype(np.int32), At[nonzero],
                           np.concatenate([rows.upper[up], -rows.lower[lo]]), Y)


_T_COST = np.eye(13)[12]  # the phase-one LP's cost: t
_T_LOWER = np.where(_T_COST > 0, 0.0, -np.inf)


def solve_phase_one(start: np.ndarray, index: np.ndarray, value: np.ndarray, bound: np.ndarray, Y: np.ndarray) -> float:
    """The LP of ``phase_one_rows`` given as its matrix ``[[G_up, -s_up], [-G_lo, -s_lo], [L, 0]]`` in
    column-wise sparse form (``start`` of columns 0 .. 12, int32 ``index``, ``value``), the right-hand
    sides ``bound`` of its inequality rows and ``Y``: its optimal t, NaN if HiGHS does not find one."""
    import highspy

    n_ub = len(bound)
    m = n_ub + len(Y)
    h = _highs()
    h.passModel(13, m, len(value), int(highspy.MatrixFormat.kColwise), int(highspy.ObjSense.kMinimize), 0.0,
                _T_COST, _T_LOWER, np.full(13, np.inf), np.concatenate([np.full(n_ub, -np.inf), Y]),
                np.concatenate([bound, Y]), start, index, value, np.zeros(13, dtype=np.int32))
    h.run()
    if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
        return float("nan")
    return float(h.getSolution().col_value[12])
