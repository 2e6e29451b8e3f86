"""``min-max``: the load distribution that keeps the largest utilisation of any limit smallest.

The criterion. Every finite limit k of an instance gives a ratio g_k(f) / limit_k, the utilisation of that
limit (its *peak* or *worst-case* utilisation: the share of the limit used, not a sum or mean over limits):

- a force or wrist-torque component f_j against the bound on the side it approaches: ``f_j / upper_j``
  for ``upper_j > 0`` and ``f_j / lower_j`` for ``lower_j < 0`` (a component of the other sign does not
  approach that bound and its ratio is negative);
- a joint torque tau_ij = b_ij + J_i^T f_i against its limit: ``|tau_ij| / tau_max_ij`` (instances with arms,
  ``torque_limits=True``).

The method solves, exactly, the linear program

    minimise t  over (f, t)  subject to  L f = Y,  g_k(f) <= t limit_k  for every ratio row,  t >= 0,

so that ``t* = min_f max_k g_k(f) / limit_k`` is the smallest worst-case utilisation any f can have, and
``f`` is within every limit if and only if ``t* <= 1``. Scaling every bound and tau_max by lambda scales t*
by 1/lambda wherever the bounds contain 0 (``lower <= 0 <= upper``). A bound that does not (``upper_j <= 0``
or ``lower_j >= 0``: it forbids f_j = 0) is no limit to be used up: its ratio is not defined by the rule
above, so it enters the LP as a hard constraint ``f_j <= upper_j`` (or ``>= lower_j``), not scaled with t,
and does not count in t*. No built-in set has such a bound.

This is the utilisation of the metrics' ``utilisation`` column (``bench.grade.metrics``, computed there
on its own from the answer). The literature also uses others: the distance from the middle of each
box (``gradient-projection``'s "limits" criterion), a sum of squared ratios (``min-torque`` for joints),
or margins in newtons; t* is none of those.

Where the instance has no finite limit every f ties, t* is NaN and the answer is the minimum-norm one.

How it is solved. The LP is written in the paper's eps-space, ``f = Phi Y + Psi eps`` (eq. 14 with the
proposed M at c1 = 1/2, eq. 22), so that ``L f = Y`` holds by construction and the LP has the 7 unknowns
(eps, t) and no equality row; HiGHS solves it (``highspy``, dual simplex, feasibility tolerances 1e-10).

Ties. The LP's optimal set is often more than a point (every f whose worst ratio is t*, whichever rows
are below it), so a second stage picks one answer: the least ``1/2 f^T W f`` (W the weights, as for every
weighted method) among all f with ``L f = Y`` and ``g_k(f) <= t2 limit_k``, ``t2 = t* (1 + 1e-10)``,
solved by the suite's exact eps-space QP (``_eps_qp``, as ``s-inverse-qp``) with each ratio row's limit
multiplied by t2. The widening keeps the second stage's feasible set from being a single point that
rounding could empty, and makes it a polytope with interior that moves continuously with the data, so
the answer (its projection of 0 in the W-norm) is unique and moves continuously along a trajectory. It
costs at most 1e-10 of t* in utilisation.

Status: ``solved`` when ``t* <= 1 + 1e-9`` (1e-9: the margin beyond which the suite certifies
infeasibility); otherwise ``infeasible``, with f the least-utilisation answer above and the message
giving t*. ``info["t_star"]`` is t*.
"""

from __future__ import annotations

import math

import numpy as np

from ldbench import problems

from . import _eps_qp as kernels
from .base import Method, Solution
from .s_inverse import proposed_closed_form
from .s_inverse_qp import warm_up as warm_up_eps_space
from .weights import check_weights, resolve_weights

INFEASIBLE_MARGIN = 1e-9  # t* above 1 + this: no f meets the limits
TIE_WIDENING = 1e-10      # relative widening of t* in the second stage
TIE_FLOOR = 1e-12         # absolute floor of t2 where t* = 0
LP_TOLERANCE = 1e-10      # HiGHS primal and dual feasibility tolerances


def eps_space(p: problems.LoadProblem) -> tuple[np.ndarray, np.ndarray]:
    """``f0 = Phi Y`` (c1 = 1/2, eq. 22) and ``Psi = [-inv(L1); inv(L2)]`` (12, 6): f = f0 + Psi eps."""
    f0 = proposed_closed_form(p, 0.5)
    Psi = np.zeros((12, 6))
    Psi[:6] = -np.asarray(problems.rigid_body.grasp_matrix_inv(p.r1))
    Psi[6:] = np.asarray(problems.rigid_body.grasp_matrix_inv(p.r2))
    return f0, Psi


def ratio_rows(p: problems.LoadProblem, torque_limits: bool = True):
    """The LP's rows ``A [eps; t] <= b`` (module docstring), ratio rows first, hard rows after.

    Returns ``(A (m, 7), b (m,), n_ratio, f0, Psi)``."""
    f0, Psi = eps_space(p)
    lower, upper = p.lower, p.upper
    up_ratio = np.isfinite(upper) & (upper > 0)   # f_j <= t u_j
    lo_ratio = np.isfinite(lower) & (lower < 0)   # f_j >= t l_j
    up_hard = np.isfinite(upper) & (upper <= 0)   # f_j <= u_j
    lo_hard = np.isfinite(lower) & (lower >= 0)   # f_j >= l_j
    blocks = [(Psi[up_ratio], -upper[up_ratio], -f0[up_ratio]),
              (-Psi[lo_ratio], lower[lo_ratio], f0[lo_ratio])]
    if torque_limits and p.arms is not None:
        a = p.arms
        for J, bias, tau, part in ((a.J1, a.bias1, a.tau_max1, slice(0, 6)), (a.J2, a.bias2, a.tau_max2, slice(6, 12))):
            limited = np.isfinite(tau)
            C = (J.T @ Psi[part])[limited]                          # tau = c0 + C eps
            c0 = (bias + J.T @ f0[part])[limited]
            blocks += [(C, -tau[limited], -c0), (-C, -tau[limited], c0)]  # +-tau_k <= t tau_max_k
    n_ratio = sum(len(t) for _, t, _ in blocks)
    blocks += [(Psi[up_hard], np.zeros(int(up_hard.sum())), upper[up_hard] - f0[up_hard]),
               (-Psi[lo_hard], np.zeros(int(lo_hard.sum())), f0[lo_hard] - lower[lo_hard])]
    A = np.concatenate([np.column_stack([G, t]) for G, t, _ in blocks])
    b = np.concatenate([v for _, _, v in blocks])
    return A, b, n_ratio, f0, Psi


class _LP:
    """One HiGHS object per method, reused from one instance to the next (the model is passed anew)."""

    def __init__(self) -> None:
        import highspy

        from .qp_qpsolvers import _swallow_highs_banner

        _swallow_highs_banner()
        self.highspy = highspy
        self.h = highspy.Highs()
        for option, value in (("output_flag", False), ("presolve", "off"), ("solver", "simplex"),
                              ("simplex_strategy", 1), ("primal_feasibility_tolerance", LP_TOLERANCE),
                              ("dual_feasibility_tolerance", LP_TOLERANCE)):
            self.h.setOptionValue(option, value)

    def solve(self, A: np.ndarray, b: np.ndarray) -> tuple[str, np.ndarray | None, int]:
        """min t s.t. A [eps; t] <= b, t >= 0: (outcome "optimal" / "infeasible" / HiGHS's text, x, iterations)."""
        hs = self.highspy
        m = A.shape[0]
        lp = hs.HighsLp()
        lp.num_col_, lp.num_row_ = 7, m
        lp.col_cost_ = np.r_[np.zeros(6), 1.0]
        lp.col_lower_ = np.r_[np.full(6, -hs.kHighsInf), 0.0]
        lp.col_upper_ = np.full(7, hs.kHighsInf)
        lp.row_lower_ = np.full(m, -hs.kHighsInf)
        lp.row_upper_ = b
        lp.a_matrix_.format_ = hs.MatrixFormat.kRowwise
        lp.a_matrix_.start_ = np.arange(0, 7 * m + 1, 7, dtype=np.int32)
        lp.a_matrix_.index_ = np.tile(np.arange(7, dtype=np.int32), m)
        lp.a_matrix_.value_ = A.ravel()
        self.h.passModel(lp)
        self.h.run()
        status = self.h.getModelStatus()
        iterations = int(self.h.getInfo().simplex_iteration_count)
        if status == hs.HighsModelStatus.kOptimal:
            return "optimal", np.array(self.h.getSolution().col_value), iterations
        if status == hs.HighsModelStatus.kInfeasible:
            return "infeasible", None, iterations
        return self.h.modelStatusToString(status), None, iterations


_warmed = False


def warm_up() -> None:
    """Load (or compile, the first time: numba ``cache=True``) the kernels with the argument types the
    second stage passes, so that no call of ``solve`` compiles (a first compilation takes seconds)."""
    global _warmed
    if _warmed:
        return
    warm_up_eps_space()
    _warmed = True
    try:
        box = problems.LoadProblem(mass=1.0, inertia=np.eye(3) * 0.1, r1=[0.1, 0, 0], r2=[-0.1, 0, 0],
                                   lower=np.full(12, -100.0), upper=np.full(12, 100.0))
        arms = problems.Arms(np.eye(6), np.eye(6), np.zeros(6), np.zeros(6), np.full(6, 100.0), np.full(6, 100.0))
        method = MinMax()
        for p in (box, box.replace(arms=arms), problems.LoadProblem(mass=1.0, inertia=np.eye(3) * 0.1,
                                                                    r1=[0.1, 0, 0], r2=[-0.1, 0, 0])):
            method.solve(p)
    except BaseException:
        _warmed = False
        raise


class MinMax(Method):
    name = "min-max"
    summary = ("least worst-case utilisation max_k g_k(f)/limit_k of every force, wrist and joint limit: "
               "LP (HiGHS), ties to the minimum norm")
    parameters = {"weights": "instance", "length": 1.0, "torque_limits": True}
    parameter_types = {"weights": (str, np.ndarray)}
    capabilities = frozenset({"force_limits", "torque_limits", "weights", "infeasibility"})
    requires = ("highspy", "numba")

    def check_parameters(self) -> None:
        check_weights(self.name, self.params["weights"], self.params["length"])
        self._lp: _LP | None = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_lp"] = None  # a HiGHS object does not pickle (process executors); rebuilt on first use
        return state

    @staticmethod
    def warm_up() -> None:
        warm_up()

    def prepare(self, p: problems.LoadProblem) -> None:
        warm_up()
        if self._lp is None:
            self._lp = _LP()

    def solve(self, p: problems.LoadProblem) -> Solution:
        if self._lp is None:
            self.prepare(p)
        torque = bool(self.params["torque_limits"])
        A, b, n_ratio, f0, Psi = ratio_rows(p, torque)
        info: dict = {"t_star": math.nan, "lp_iterations": 0}
        t_star, f_lp = math.nan, None
        if A.shape[0]:
            outcome, x, info["lp_iterations"] = self._lp.solve(A, b)
            if outcome == "infeasible":
                return Solution.failure("infeasible", "no f meets the bounds that exclude 0 (hard rows of the LP)",
                                        **info)
            if outcome != "optimal":
                return Solution.failure("failed", f"HiGHS stopped: {outcome}", **info)
            t_star = float(x[6]) if n_ratio else 0.0
            info["t_star"] = t_star
            f_lp = f0 + Psi @ x[:6]
        f, stage2 = self._least_norm(p, t_star, torque)
        info["tie_break"] = stage2
        if f is None:
            f = f_lp  # the second stage's set emptied by rounding: the LP's own vertex (same t*)
        if not math.isnan(t_star) and t_star > 1.0 + INFEASIBLE_MARGIN:
            return Solution(f, "infeasible", None,
                            f"t* = {t_star:.9g} > 1: no f meets every limit; f is the least-utilisation answer "
                            f"(every limit used at most t* times)", info)
        return Solution(f, "solved", None, "", info)

    def _least_norm(self, p: problems.LoadProblem, t_star: float, torque: bool) -> tuple[np.ndarray | None, str]:
        """The second stage (module docstring): the least-norm f with every ratio row's limit times t2."""
        # Writeable copies, always: numba compiles one kernel per argument type, and a read-only array is
        # another type (warm_up compiles exactly these).
        w = np.array(resolve_weights(self.params["weights"], self.params["length"], p), dtype=float)
        lower, upper = np.array(p.lower, dtype=float), np.array(p.upper, dtype=float)
        arms = p.arms if torque else None
        t2 = math.inf
        if not math.isnan(t_star):
            t2 = max(t_star * (1.0 + TIE_WIDENING), TIE_FLOOR)
            lower = np.where(lower < 0, lower * t2, lower)
            upper = np.where(upper > 0, upper * t2, upper)
        state = np.zeros(kernels.STATE_SIZE, dtype=np.int64)
        f, eps = np.empty(12), np.empty(6)
        for _ in range(3):  # widen further if rounding empties the set (never seen on the built-in sets)
            if arms is not None:
                code = kernels.solve_arms(p.r1, p.r2, p.Y, lower, upper, w, 0.5, arms.J1, arms.J2, arms.bias1,
                                          arms.bias2, arms.tau_max1 * (t2 if math.isfinite(t2) else 1.0),
                                          arms.tau_max2 * (t2 if math.isfinite(t2) else 1.0), state, f, eps)
            else:
                code = kernels.solve_box(p.r1, p.r2, p.Y, lower, upper, w, 0.5, state, f, eps)
            if code & 3 == kernels.SOLVED:
                return f, "minimum norm"
            if math.isinf(t2):
                break
            grow = 1.0 + 100.0 * TIE_WIDENING
            lower = np.where(lower < 0, lower * grow, lower)
            upper = np.where(upper > 0, upper * grow, upper)
            t2 *= grow
        return None, "LP vertex"


METHODS = [MinMax]
