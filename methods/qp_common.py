"""The QP minimum-norm load distribution shared by ``qp-cvxpy``, ``qp-osqp`` and ``qp-qpsolvers``.

One formulation for all three stacks::

    minimise    1/2 f^T diag(w) f
    subject to  L f = Y                                          (eqs. 3, 6)
                lower <= f <= upper
                -tau_max_i <= bias_i + J_i^T f_i <= tau_max_i    (eq. 1; instances with arms, torque_limits=True)
                f_i in the friction cone of contact i            (instances with contacts; ``methods.contacts``)

``w`` follows the shared weights rule (``methods.weights``); with no limit active the optimum is the
weighted minimum-norm solution ``f = W^-1 L^T (L W^-1 L^T)^-1 Y`` of ``pinv-weighted``.

Every linear row is written ``g_lower <= G f <= g_upper`` with ``G = [I_12; C]``, ``C`` the joint rows
``blockdiag(J1^T, J2^T)`` followed by the contact rows, ``g = [lower, upper]`` for the first 12 rows and
``-tau_max - bias``, ``tau_max - bias`` for the joint rows (``+-inf`` where a row has no limit). With
``cone="pyramid"`` (the default) the friction cones are the inscribed pyramids' rows of ``C``; with
``cone="soc"`` they stay second-order cones (``QPForm.cones``) and only ``qp-cvxpy`` takes them.

Status mapping (``conclude``): a backend's own status is first mapped to an ``Outcome``; an "optimal"
answer is then checked (primal residual and limit violations, with the thresholds of the metrics) and
becomes ``solved`` only if it passes; a claim of infeasibility, or a failure the backend does not explain,
becomes ``infeasible`` only when a phase-one LP confirms that no f meets the limits; everything else
(early stops, reduced accuracy, numerical errors) is ``failed``.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from ldbench import problems

from ldbench.problems.contact import DEFAULT_FACETS, MIN_FACETS

from . import contacts as contact_rows
from .base import Method, MethodError, Solution, Status
from .weights import check_weights, resolve_weights

# Acceptance of an "optimal" answer: the thresholds of the metrics (DESIGN section 5), so that a QP
# method's "solved" always means "honest": scaled residual <= 1e-6 and every limit met to
# 1e-6 (absolute) + 1e-6 x the bound.
ACCEPT_RESIDUAL = 1e-6
ACCEPT_ABS = 1e-6
ACCEPT_REL = 1e-6
# A phase-one LP certifies infeasibility when the smallest achievable scaled violation exceeds this.
INFEASIBLE_MARGIN = 1e-9

FALLBACKS = ("none", "least-violation")
COMMON_PARAMETERS: dict[str, Any] = {
    "weights": "instance",
    "length": 1.0,
    "torque_limits": True,
    "fallback": "none",
    "facets": DEFAULT_FACETS,
}


# ----------------------------------------------------------------------------------------------------
# The formulation

@dataclass(frozen=True, eq=False)
class QPForm:
    """The QP of one instance (module docstring): cost weights ``w`` (12,), ``L`` (6, 12), ``Y`` (6,),
    the linear rows ``g_lower <= G f <= g_upper`` (m = 12 + joint rows + contact rows) and the
    second-order cones ``|A[1:] f| <= A[0] f`` of ``cones`` (c, 3, 12; none unless ``cone="soc"``).
    ``unit`` (m,) is the size of a violation of rows whose limits are 0 (contact rows), ``contact_arm``
    the arm (0, 1) of each contact row, ``facets`` the sides of the pyramid that replaces the cones
    where a linear form is needed (``linearised``)."""

    w: np.ndarray
    L: np.ndarray
    Y: np.ndarray
    G: np.ndarray
    g_lower: np.ndarray
    g_upper: np.ndarray
    n_joint: int
    n_contact: int = 0
    cones: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 12)))
    unit: np.ndarray | None = None
    contact_arm: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    facets: int = DEFAULT_FACETS

    @property
    def lower(self) -> np.ndarray:
        return self.g_lower[:12]

    @property
    def upper(self) -> np.ndarray:
        return self.g_upper[:12]

    @property
    def C(self) -> np.ndarray:
        """The rows beyond the bounds: joint-torque rows ``blockdiag(J1^T, J2^T)``, then contact rows."""
        return self.G[12:]

    @property
    def c_lower(self) -> np.ndarray:
        return self.g_lower[12:]

    @property
    def c_upper(self) -> np.ndarray:
        return self.g_upper[12:]

    @property
    def limited(self) -> np.ndarray:
        """Rows with at least one finite limit."""
        return np.isfinite(self.g_lower) | np.isfinite(self.g_upper)

    @property
    def has_limits(self) -> bool:
        return bool(self.limited.any()) or len(self.cones) > 0

    @property
    def equal(self) -> np.ndarray:
        """Rows whose two limits coincide (equality rows, e.g. n_i = 0 of a point contact)."""
        return np.isfinite(self.g_lower) & (self.g_lower == self.g_upper)

    @property
    def scale(self) -> np.ndarray:
        """Per row, the largest finite |limit| (where that is 0: the row's ``unit``, else 1; 1 where the row
        is unlimited): the unit in which a violation of the row is measured."""
        lo = np.where(np.isfinite(self.g_lower), np.abs(self.g_lower), 0.0)
        hi = np.where(np.isfinite(self.g_upper), np.abs(self.g_upper), 0.0)
        s = np.maximum(lo, hi)
        fallback = 1.0 if self.unit is None else self.unit
        return np.where(s > 0, s, fallback)

    @property
    def cone_scale(self) -> np.ndarray:
        """The unit of a cone's violation: the instance's force scale max(1 N, |Y_F|inf)."""
        return np.full(len(self.cones), max(1.0, float(np.abs(self.Y[:3]).max())))

    def shape_key(self) -> tuple:
        """What a prepared solver depends on: the joint and contact row counts, which limits are finite,
        which rows are equalities and how many cones there are."""
        return (self.n_joint, self.n_contact, tuple(np.isfinite(self.g_lower)), tuple(np.isfinite(self.g_upper)),
                tuple(self.equal), len(self.cones), tuple(self.contact_arm))

    def cone_excess(self, f) -> np.ndarray:
        """``|A[1:] f| - A[0] f`` of every cone (> 0 outside it), in N."""
        if not len(self.cones):
            return np.zeros(0)
        v = self.cones @ np.asarray(f, dtype=float)
        return np.hypot(v[:, 1], v[:, 2]) - v[:, 0]

    def linearised(self) -> "QPForm":
        """The same QP with each cone replaced by the rows of its inscribed pyramid (``facets`` sides)."""
        if not len(self.cones):
            return self
        rows = contact_rows.friction_pyramid_rows(self.cones, self.facets)
        k = self.facets
        unit = np.concatenate([self.scale if self.unit is None else self.unit, np.repeat(self.cone_scale, k)])
        cone_arm = (np.abs(self.cones[:, 1, 6:]).sum(axis=1) > 0).astype(int)  # t1 row: on F_1 or F_2
        arm = np.concatenate([self.contact_arm, np.repeat(cone_arm, k)])
        return QPForm(w=self.w, L=self.L, Y=self.Y, G=np.vstack([self.G, rows]),
                      g_lower=np.concatenate([self.g_lower, np.full(len(rows), -np.inf)]),
                      g_upper=np.concatenate([self.g_upper, np.zeros(len(rows))]), n_joint=self.n_joint,
                      n_contact=self.n_contact + len(rows), unit=unit, contact_arm=arm, facets=self.facets)

    def cost(self, f) -> float:
        f = np.asarray(f, dtype=float)
        return 0.5 * float(f @ (self.w * f))

    def residual(self, f) -> float:
        """The metrics' scaled residual of ``L f = Y``: force and torque parts, each over max(1, |Y_part|)."""
        r = np.abs(self.L @ f - self.Y)
        return max(r[:3].max() / max(1.0, np.abs(self.Y[:3]).max()),
                   r[3:].max() / max(1.0, np.abs(self.Y[3:]).max()))

    def excess(self, f) -> np.ndarray:
        """Signed excess of every row over its limits: G f - clip(G f, g_lower, g_upper) (m,)."""
        g = self.G @ f
        return g - np.clip(g, self.g_lower, self.g_upper)

    def violation(self, f) -> float:
        """Largest excess over a limit in units of the acceptance tolerance 1e-6 + 1e-6 |bound|
        (<= 1 means within limits as the metrics count it); a cone's bound is its ``mu n . F``."""
        e = self.excess(f)
        bound = np.abs(np.where(e > 0, self.g_upper, self.g_lower))
        bound = np.where(np.isfinite(bound), bound, 0.0)
        worst = float((np.abs(e) / (ACCEPT_ABS + ACCEPT_REL * bound)).max(initial=0.0))
        if len(self.cones):
            c = self.cone_excess(f)
            normal = np.abs(self.cones[:, 0] @ np.asarray(f, dtype=float))
            worst = max(worst, float((np.maximum(c, 0.0) / (ACCEPT_ABS + ACCEPT_REL * normal)).max()))
        return worst

    def min_norm(self) -> np.ndarray:
        """The weighted minimum-norm solution of L f = Y (no limits): W^-1 L^T (L W^-1 L^T)^-1 Y."""
        wi = 1.0 / self.w
        LW = self.L * wi
        return wi * (self.L.T @ np.linalg.solve(LW @ self.L.T, self.Y))


def joint_rows(p: problems.LoadProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``C = blockdiag(J1^T, J2^T)``, ``-tau_max - bias``, ``tau_max - bias`` of an instance with arms (eq. 1)."""
    a = p.arms
    n1, n2 = a.dofs
    C = np.zeros((n1 + n2, 12))
    C[:n1, :6] = a.J1.T
    C[n1:, 6:] = a.J2.T
    tau = np.concatenate([a.tau_max1, a.tau_max2])
    bias = np.concatenate([a.bias1, a.bias2])
    return C, -tau - bias, tau - bias


def formulate(p: problems.LoadProblem, weights="instance", length: float = 1.0,
              torque_limits: bool = True, cone: str = "pyramid", facets: int = DEFAULT_FACETS) -> QPForm:
    """The QP of instance ``p`` (module docstring); joint rows only with arms and ``torque_limits``, contact
    rows (and with ``cone="soc"`` cones) only with contacts."""
    w = resolve_weights(weights, length, p)
    G = np.eye(12)
    lo, hi = np.array(p.lower), np.array(p.upper)
    n_joint = 0
    if torque_limits and p.arms is not None:
        C, c_lo, c_hi = joint_rows(p)
        G = np.vstack([G, C])
        lo, hi = np.concatenate([lo, c_lo]), np.concatenate([hi, c_hi])
        n_joint = C.shape[0]
    form = QPForm(w=np.array(w, dtype=float), L=np.array(p.L), Y=np.array(p.Y), G=G, g_lower=lo, g_upper=hi,
                  n_joint=n_joint, facets=int(facets))
    if p.contacts is None:
        return form
    cc = contact_rows.contact_constraints(p, cone, facets)
    return QPForm(w=form.w, L=form.L, Y=form.Y, G=np.vstack([G, cc.D]), g_lower=np.concatenate([lo, cc.lower]),
                  g_upper=np.concatenate([hi, cc.upper]), n_joint=n_joint, n_contact=cc.rows, cones=cc.cones,
                  unit=np.concatenate([form.scale, cc.unit]), contact_arm=cc.arm, facets=int(facets))


# ----------------------------------------------------------------------------------------------------
# Infeasibility: the phase-one LP and the least-violation wrench

def phase_one(form: QPForm) -> float:
    """The smallest achievable scaled violation ``t* = min max_j excess_j / scale_j`` over L f = Y.

    Solved as the LP ``min t  s.t.  L f = Y,  G_j f - scale_j t <= g_upper_j,
    -G_j f - scale_j t <= -g_lower_j,  t >= 0`` with HiGHS (scipy). ``t* > INFEASIBLE_MARGIN`` certifies
    that no f meets the limits. Returns NaN if the LP solver itself fails.
    """
    from scipy.optimize import linprog

    if len(form.cones):
        return conic_phase_one(form)
    s = form.scale
    up, lo = np.isfinite(form.g_upper), np.isfinite(form.g_lower)
    if not (up.any() or lo.any()):
        return 0.0
    A_ub = np.vstack([np.hstack([form.G[up], -s[up, None]]), np.hstack([-form.G[lo], -s[lo, None]])])
    b_ub = np.concatenate([form.g_upper[up], -form.g_lower[lo]])
    A_eq = np.hstack([form.L, np.zeros((6, 1))])
    c = np.zeros(13)
    c[-1] = 1.0
    bounds = [(None, None)] * 12 + [(0.0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=form.Y, bounds=bounds, method="highs")
    if res.status != 0:
        return math.nan
    return float(res.x[-1])


def conic_phase_one(form: QPForm) -> float:
    """``phase_one`` of a form with friction cones: ``min t`` subject to L f = Y, every linear row within
    its limits up to ``scale_j t`` and every cone up to ``cone_scale t`` (``|A[1:] f| <= A[0] f + s t``),
    a second-order cone program solved with clarabel (tolerances 1e-10; an AlmostSolved answer counts, with
    the smaller of its primal and dual objective). NaN if clarabel does not solve it."""
    import clarabel
    import scipy.sparse as sp

    s = form.scale
    up, lo = np.isfinite(form.g_upper), np.isfinite(form.g_lower)
    blocks = [np.hstack([form.L, np.zeros((6, 1))]),
              np.hstack([form.G[up], -s[up, None]]), np.hstack([-form.G[lo], -s[lo, None]]), -np.eye(13)[12:]]
    b = [form.Y, form.g_upper[up], -form.g_lower[lo], np.zeros(1)]
    cones = [clarabel.ZeroConeT(6), clarabel.NonnegativeConeT(int(up.sum() + lo.sum() + 1))]
    for A, sc in zip(form.cones, form.cone_scale):
        block = np.hstack([A, np.zeros((3, 1))])
        block[0, 12] = sc
        blocks.append(-block)
        b.append(np.zeros(3))
        cones.append(clarabel.SecondOrderConeT(3))
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    q = np.zeros(13)
    q[12] = 1.0
    solver = clarabel.DefaultSolver(sp.csc_matrix((13, 13)), q, sp.csc_matrix(np.vstack(blocks)),
                                    np.concatenate(b), cones, settings)
    sol = solver.solve()
    if str(sol.status) not in ("Solved", "AlmostSolved"):
        return math.nan
    # the smaller of the primal t and the dual objective (a lower bound on t*), so that a reduced-accuracy
    # solve near a threshold still gives a conservative value
    return max(min(float(sol.x[12]), float(sol.obj_val_dual)), 0.0)


def _solve_dense_qp(form: QPForm, lower: np.ndarray, upper: np.ndarray) -> np.ndarray | None:
    """The exact optimum of the QP with the given row limits (DAQP, dual active set); None if it fails."""
    import daqp

    H = np.ascontiguousarray(np.diag(form.w))
    A = np.ascontiguousarray(np.vstack([form.G[12:], form.L]))
    bu = np.concatenate([np.where(np.isfinite(upper), upper, 1e30), form.Y])
    bl = np.concatenate([np.where(np.isfinite(lower), lower, -1e30), form.Y])
    sense = np.zeros(bu.size, dtype=np.intc)
    sense[-6:] = 5  # equality rows
    eq = np.flatnonzero(np.isfinite(lower) & (lower == upper))
    keep, _ = independent_rows(QPForm(form.w, form.L, form.Y, form.G, lower, upper, form.n_joint), eq)
    sense[eq[keep]] = 5
    dropped = np.setdiff1d(eq, eq[keep])  # implied by the kept rows (or inconsistent: DAQP then fails)
    bu[dropped], bl[dropped] = 1e30, -1e30
    x, _, exitflag, _ = daqp.solve(H, np.zeros(12), A, bu, bl, sense, primal_tol=1e-10)
    return np.array(x) if exitflag >= 1 else None


def least_violation_form(form: QPForm) -> tuple[np.ndarray, np.ndarray]:
    """The least-violation wrench of a formulated instance and its row excess; see ``least_violation``."""
    from scipy.optimize import lsq_linear

    if len(form.cones):  # the cones as their inscribed pyramids: the rows below are linear
        form = form.linearised()
    if not form.has_limits:
        return form.min_norm(), np.zeros(form.G.shape[0])
    f0 = form.min_norm()
    N = null_space_of(form.L)
    rows = form.limited
    G, s = form.G[rows], form.scale[rows]
    lo, hi = form.g_lower[rows], form.g_upper[rows]
    # Stage 1: min_z,g || (G (f0 + N z) - g) / s ||^2 with g inside the limits (bounded least squares);
    # a row pinned by lower == upper has g fixed there instead of a variable.
    free = lo < hi
    A = np.hstack([(G @ N) / s[:, None], -np.diag(1.0 / s)[:, free]])
    b = (np.where(free, 0.0, lo) - G @ f0) / s
    lb = np.concatenate([np.full(6, -np.inf), lo[free]])
    ub = np.concatenate([np.full(6, np.inf), hi[free]])
    res = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-12, lsq_solver="exact")
    f1 = f0 + N @ res.x[:6]
    excess = form.excess(f1)
    excess[np.abs(excess) <= 1e-12 * form.scale] = 0.0  # rounding of a feasible row
    if not np.any(excess):
        best = _solve_dense_qp(form, form.g_lower, form.g_upper)
        return (f1, excess) if best is None else (best, form.excess(best))
    # Stage 2: the excess e* is unique; among all f with G f - e* inside the limits take the weighted
    # minimum norm (limits widened by 1e-12 of their scale so that rounding cannot make the set empty).
    slack = 1e-12 * form.scale
    best = _solve_dense_qp(form, form.g_lower + excess - slack, form.g_upper + excess + slack)
    if best is None:
        return f1, excess
    return best, form.excess(best)


def least_violation(p: problems.LoadProblem, weights="instance", length: float = 1.0,
                    torque_limits: bool = True, facets: int = DEFAULT_FACETS) -> np.ndarray:
    """The minimum-violation wrench f (12,) of instance ``p``: the fallback answer of an infeasible instance.

    Definition. Every limit row j (force bound, wrist-torque bound, joint-torque limit) has the excess
    ``e_j(f) = G_j f - clip(G_j f, lower_j, upper_j)`` and the scale ``s_j`` = its largest finite |limit|
    (1 if that is 0). Among all f with ``L f = Y`` the excess vector that minimises ``sum_j (e_j / s_j)^2``
    is unique (strictly convex in e over a convex set); call it e*. The answer is the unique f with
    ``L f = Y`` and ``lower_j + e*_j <= G_j f <= upper_j + e*_j`` of least ``1/2 f^T diag(w) f``
    (weights as in ``methods.weights``). On a feasible instance e* = 0 and the answer is the QP optimum.

    Computed in two stages: a bounded least-squares problem (scipy ``lsq_linear``, BVLS) in the null-space
    coordinates of L for e*, then the weighted minimum-norm QP over the shifted limits with DAQP
    (limits widened by 1e-12 of their scale against rounding; should DAQP fail there, the stage-1
    minimiser, which has the same excess, is returned).
    """
    return least_violation_form(formulate(p, weights, length, torque_limits, "pyramid", facets))[0]


def independent_rows(form: QPForm, rows: np.ndarray, tol: float = 1e-10) -> tuple[np.ndarray, bool]:
    """Of the equality rows ``G[rows] f = g_upper[rows]``, those to keep beside ``L f = Y`` (a maximal set
    independent of L and of each other: QR with column pivoting on their components in the null space of
    L), and whether the rows left out hold wherever the kept ones do (False: inconsistent equalities)."""
    from scipy.linalg import qr

    G, g = form.G[rows], form.g_upper[rows]
    if not len(G):
        return np.zeros(0, dtype=int), True
    _, R, piv = qr((G @ null_space_of(form.L)).T, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    keep = np.sort(piv[:int((d > tol * max(d.max(initial=0.0), np.finfo(float).tiny)).sum())])
    E, e = np.vstack([form.L, G]), np.concatenate([form.Y, g])
    x = np.linalg.lstsq(np.vstack([form.L, G[keep]]), np.concatenate([form.Y, g[keep]]), rcond=None)[0]
    # each row's residual against the size of its terms (|E_j| |x|, |E_j|inf |x|inf, |e_j|): unit-free
    size = np.maximum(np.maximum(np.abs(e), np.abs(E) @ np.abs(x)), np.abs(E).max(axis=1) * np.abs(x).max())
    return keep, bool((np.abs(E @ x - e) <= tol * np.maximum(size, np.finfo(float).tiny)).all())


def null_space_of(L: np.ndarray) -> np.ndarray:
    """A (12, 6) basis of the null space of ``L = [L1 L2]``: ``[-inv(L1) L2; I]``, from L's blocks."""
    L1, L2 = L[:, :6], L[:, 6:]
    # inv(L1) = [[I, 0], [-B, I]] where L1 = [[I, 0], [B, I]].
    inv_L1 = np.eye(6)
    inv_L1[3:, :3] = -L1[3:, :3]
    return np.vstack([-inv_L1 @ L2, np.eye(6)])


# ----------------------------------------------------------------------------------------------------
# Status mapping

class Outcome(enum.Enum):
    """A backend's own status, mapped before the answer is checked."""

    OPTIMAL = "optimal"        # the backend reports an optimal point
    INFEASIBLE = "infeasible"  # the backend claims that the constraints are inconsistent
    UNKNOWN = "unknown"        # the backend gives up without saying why
    INACCURATE = "inaccurate"  # the backend stopped with an answer of reduced accuracy
    LIMIT = "limit"            # an iteration or time limit stopped it
    ERROR = "error"            # numerical trouble, non-convexity, unboundedness, an exception


def conclude(form: QPForm, outcome: Outcome, x, raw_status: str, *, fallback: str = "none",
             info: dict | None = None) -> Solution:
    """The honest ``Solution`` for a backend's outcome (module docstring).

    ``x`` is the backend's primal answer (or None); ``raw_status`` its own status text, kept in
    ``info["solver_status"]``. ``solved`` needs an optimal outcome whose x passes the residual and limit
    checks; ``infeasible`` needs a phase-one LP to confirm; with ``fallback="least-violation"`` an
    infeasible answer carries the least-violation wrench.
    """
    info = dict(info or {})
    info["solver_status"] = str(raw_status)
    x = None if x is None else np.asarray(x, dtype=float).reshape(-1)
    have_x = x is not None and x.shape == (12,) and bool(np.isfinite(x).all())
    if outcome is Outcome.OPTIMAL:
        if not have_x:
            return Solution.failure(Status.FAILED.value, f"solver reported {raw_status} without a finite answer", **info)
        residual, violation = form.residual(x), form.violation(x)
        info.update(residual=residual, violation=violation)
        if residual > ACCEPT_RESIDUAL:
            return Solution(x, Status.FAILED.value, None,
                            f"solver reported {raw_status} but the residual of L f = Y is {residual:.3g} > {ACCEPT_RESIDUAL:g}", info)
        if violation > 1.0:
            return Solution(x, Status.FAILED.value, None,
                            f"solver reported {raw_status} but f exceeds a limit by {violation:.3g} x the tolerance "
                            f"({ACCEPT_ABS:g} + {ACCEPT_REL:g} |bound|)", info)
        return Solution(x, Status.SOLVED.value, None, "", info)
    if outcome in (Outcome.INFEASIBLE, Outcome.UNKNOWN):
        margin = phase_one(form)
        info["phase_one"] = margin
        if margin > INFEASIBLE_MARGIN:
            f = np.full(12, np.nan)
            message = f"solver reported {raw_status}; phase-one LP: least scaled violation {margin:.3g}"
            if fallback == "least-violation":
                f = least_violation_form(form)[0]
                message += "; f is the least-violation wrench"
            return Solution(f, Status.INFEASIBLE.value, None, message, info)
        detail = "the LP failed" if math.isnan(margin) else f"a phase-one LP finds the limits feasible (t = {margin:.3g})"
        return Solution(x if have_x else np.full(12, np.nan), Status.FAILED.value, None,
                        f"solver reported {raw_status}, but {detail}", info)
    return Solution(x if have_x else np.full(12, np.nan), Status.FAILED.value, None,
                    f"solver stopped: {raw_status} ({outcome.value})", info)


# ----------------------------------------------------------------------------------------------------
# The common part of the three method classes

class QPMethod(Method):
    """Parameters, checks and helpers shared by the QP families (not registered itself)."""

    parameter_types: ClassVar = {"weights": (str, np.ndarray)}

    def __init__(self, **params: Any) -> None:
        super().__init__(**params)
        self._prepared: dict[tuple, Any] = {}  # solver objects per problem shape, built on first use

    def __getstate__(self) -> dict:
        # Solver objects do not pickle (process executors); they are rebuilt on first use.
        state = self.__dict__.copy()
        state["_prepared"] = {}
        return state

    def check_parameters(self) -> None:
        check_weights(self.name, self.params["weights"], self.params["length"])
        if self.params["fallback"] not in FALLBACKS:
            raise MethodError(f"{self.name}: parameter fallback={self.params['fallback']!r} is unknown; "
                              f"accepted: {', '.join(FALLBACKS)}")
        check_facets(self.name, self.params["facets"])

    def warm_phase_one(self) -> None:
        """Import what the phase one needs (scipy's HiGHS; clarabel for cones), so that the first instance a
        backend calls infeasible does not pay for the import inside the timed solve (it can take a second
        on a loaded machine, past the runner's time limit)."""
        import scipy.optimize  # noqa: F401

        if self.cone() == "soc":
            import clarabel  # noqa: F401

    def cone(self) -> str:
        """How the friction cones of contact instances are taken: "pyramid" (linear rows) or "soc"."""
        return "pyramid"

    def contact_facets(self) -> int | None:
        return self.params["facets"] if self.cone() == "pyramid" else None

    def formulate(self, p: problems.LoadProblem) -> QPForm:
        return formulate(p, self.params["weights"], self.params["length"], self.params["torque_limits"],
                         self.cone(), self.params["facets"])

    def conclude(self, form: QPForm, outcome: Outcome, x, raw_status: str, info: dict | None = None) -> Solution:
        return conclude(form, outcome, x, raw_status, fallback=self.params["fallback"], info=info)


def check_facets(owner: str, facets: int) -> None:
    if facets < MIN_FACETS:
        raise MethodError(f"{owner}: parameter facets={facets!r} breaks the rule facets >= {MIN_FACETS} "
                          f"(sides of the friction pyramid)")

