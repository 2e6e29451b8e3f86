"""``min-torque``: the load distribution of least joint-torque effort (after Zheng and Luh, 1989).

Zheng and Luh, "Optimal load distribution for two industrial robots handling a single object" (ASME J. Dyn.
Sys. Meas. Control 111(2), 1989), use the redundancy of two arms holding one object to minimise the joint
torques (their least-energy criterion) with and without bounds on them. This method solves that problem
with each joint's torque measured against its capacity::

    minimise    sum_i |diag(1 / tau_max_i) (b_i + J_i^T f_i)|^2        (tau_i = b_i + J_i^T f_i, eq. 1)
    subject to  L f = Y                                                (eqs. 3, 6)
                lower <= f <= upper
                -tau_max_i <= b_i + J_i^T f_i <= tau_max_i             (torque_limits=True)

A joint without a finite tau_max adds nothing to the cost (its weight 1 / tau_max is 0). The problem is an
exact QP. It is solved in the paper's eps-space, ``f = Phi Y + Psi eps`` (eq. 14, c1 = 1/2), where ``L f = Y``
holds by construction and six unknowns remain, by the suite's own dual active-set method (Goldfarb and
Idnani; ``ldbench.methods._eps_qp``) with the torque cost in place of the norm
(``ldbench.methods._torque_qp``). Measured against the 12-variable QP with its equality constraints passed to
DAQP directly, the kernel is about 20x faster per call with the same answers (docs/methods.md).

The cost is strictly convex in eps unless some internal wrench moves no limited joint; then the answer is
the torque-optimal f of least ``1/2 f^T W f`` (W the instance's weights), exactly where no joint has a
finite limit, and through a tie-break weight of 1e-10 (relative) otherwise (``info["tie_break"]``; not met
on any built-in arm set).

Instances without arms have no joint torques: ``failed`` with the message "needs arms: ...". The default
configuration runs the method on the arm sets only. Statuses otherwise as ``s-inverse-qp``: ``solved`` at the
optimum, ``infeasible`` when the dual method certifies that no f meets the limits (f NaN, or the
least-violation wrench with ``fallback="least-violation"``), ``failed`` at the iteration cap.
"""

from __future__ import annotations

import numpy as np

from ldbench import problems

from . import _eps_qp as kernels
from . import _torque_qp as torque_kernels
from .base import BatchSolution, Method, MethodError, Solution
from .s_inverse_qp import warm_up as warm_up_eps_space

FALLBACKS = ("none", "least-violation")
BACKENDS = ("eps-qp", "daqp")
NEEDS_ARMS = "needs arms: the joint-torque cost is defined only for instances with arms (Jacobians, tau_max)"
TIE_BREAKS = {torque_kernels.EXACT: "none", torque_kernels.REGULARISED: "regularised",
              torque_kernels.NORM_ONLY: "norm only"}
_INFEASIBLE = ("certified infeasible: a violated limit admits neither a primal step nor a bounded dual step "
               "(no f with L f = Y meets the limits)")
_FAILED = {kernels.ITERATION_LIMIT: "dual active-set method stopped at its iteration cap",
           kernels.NOT_CONVEX: "the torque cost and its tie-break are not positive definite"}


def torque_weights(tau_max) -> np.ndarray:
    """1 / tau_max per joint, 0 where a joint has no finite limit (the weights of the cost)."""
    return 1.0 / np.asarray(tau_max, dtype=float)  # tau_max > 0 (checked with the instance); 1 / inf = 0


def torque_cost(p: problems.LoadProblem, f) -> float:
    """The cost of ``f`` for instance ``p`` (module docstring); NaN without arms."""
    if p.arms is None:
        return float("nan")
    tau1, tau2 = p.arms.joint_torques(f)
    return float(np.sum((torque_weights(p.arms.tau_max1) * tau1) ** 2)
                 + np.sum((torque_weights(p.arms.tau_max2) * tau2) ** 2))


_warmed = False


def warm_up() -> None:
    """Load (or compile, the first time) the kernels, so that no timed call pays for compilation."""
    global _warmed
    if _warmed:
        return
    warm_up_eps_space()
    p = problems.LoadProblem(mass=1.0, inertia=np.eye(3) * 0.1, r1=[0.1, 0, 0], r2=[-0.1, 0, 0],
                             lower=np.full(12, -100.0), upper=np.full(12, 100.0),
                             arms=problems.Arms(np.eye(6), np.eye(6), np.zeros(6), np.zeros(6),
                                                np.full(6, 100.0), np.full(6, 100.0)))
    _warmed = True
    try:
        method = MinTorque()
        method.solve(p)
        method.solve_batch(problems.ProblemSet("warm-up", [p]))
    except BaseException:
        _warmed = False
        raise


def _positive_definite(H: np.ndarray) -> bool:
    """The kernel's test (``_torque_qp``): every Cholesky pivot above SINGULAR_PIVOT x max diag(H)."""
    top = float(np.max(np.diag(H)))
    if not top > 0.0:
        return False
    try:
        pivots = np.diag(np.linalg.cholesky(H)) ** 2
    except np.linalg.LinAlgError:
        return False
    return bool((pivots > torque_kernels.SINGULAR_PIVOT * top).all())


class MinTorque(Method):
    name = "min-torque"
    summary = ("least joint-torque effort sum (tau/tau_max)^2 under the force and joint limits "
               "(Zheng & Luh 1989); exact QP in eps-space, needs arms")
    parameters = {"torque_limits": True, "fallback": "none", "backend": "eps-qp"}
    capabilities = frozenset({"force_limits", "torque_limits", "warm_start", "batch", "infeasibility"})
    requires = ("numba", "daqp")

    def check_parameters(self) -> None:
        for key, accepted in (("fallback", FALLBACKS), ("backend", BACKENDS)):
            if self.params[key] not in accepted:
                raise MethodError(f"min-torque: parameter {key}={self.params[key]!r} is unknown; "
                                  f"accepted: {', '.join(accepted)}")
        self._limits = bool(self.params["torque_limits"])
        self._state = np.zeros(kernels.STATE_SIZE, dtype=np.int64)

    def reset(self) -> None:
        self._state[0] = 0

    @staticmethod
    def warm_up() -> None:
        warm_up()

    def prepare(self, p: problems.LoadProblem) -> None:
        warm_up()

    def solve(self, p: problems.LoadProblem) -> Solution:
        if not _warmed:
            warm_up()
        a = p.arms
        if a is None:
            return Solution.failure("failed", NEEDS_ARMS)
        if self.params["backend"] == "daqp":
            return self._solve_daqp(p)
        f, eps, flags = np.empty(12), np.empty(6), np.zeros(1, dtype=np.int64)
        code = torque_kernels.solve_torque(p.r1, p.r2, p.Y, p.lower, p.upper, p.weights, a.J1, a.J2, a.bias1,
                                           a.bias2, a.tau_max1, a.tau_max2, self._limits, self._state, f, eps, flags)
        status, iterations = code & 3, code >> 2
        info = {"iterations": iterations, "tie_break": TIE_BREAKS[int(flags[0])]}
        if status == kernels.SOLVED:
            return Solution(f, "solved", eps, "", info)
        if status == kernels.INFEASIBLE:
            if self.params["fallback"] == "least-violation":
                return Solution(self._least_violation(p), "infeasible", None,
                                _INFEASIBLE + "; f is the least-violation wrench", info)
            return Solution.failure("infeasible", _INFEASIBLE, **info)
        return Solution.failure("failed", _FAILED[status], **info)

    def _solve_daqp(self, p: problems.LoadProblem) -> Solution:
        """The same QP in the 12 components of f, ``L f = Y`` as equality rows, passed to DAQP directly;
        the tie-break as in the kernel (``_torque_qp``); the status through ``qp_common.conclude``."""
        import daqp

        from . import qp_common

        form = qp_common.formulate(p, "instance", 1.0, self._limits)
        C, _, _ = qp_common.joint_rows(p)
        s = np.concatenate([torque_weights(p.arms.tau_max1), torque_weights(p.arms.tau_max2)])
        DC = s[:, None] * C
        H = DC.T @ DC
        g = DC.T @ (s * np.concatenate([p.arms.bias1, p.arms.bias2]))
        N = qp_common.null_space_of(p.L)
        Hz = N.T @ H @ N
        tie = torque_kernels.EXACT
        if not _positive_definite(Hz):
            W = np.diag(p.weights)
            trace = np.trace(Hz)
            delta = torque_kernels.TIE_WEIGHT * trace / np.trace(N.T @ W @ N) if trace > 0 else 1.0
            tie = torque_kernels.REGULARISED if trace > 0 else torque_kernels.NORM_ONLY
            H = H + delta * W
        A = np.vstack([form.C, p.L])
        bu = np.concatenate([np.where(np.isfinite(form.g_upper), form.g_upper, 1e30), p.Y])
        bl = np.concatenate([np.where(np.isfinite(form.g_lower), form.g_lower, -1e30), p.Y])
        sense = np.zeros(bu.size, dtype=np.intc)
        sense[-6:] = 5  # equality rows
        x, _, exitflag, info = daqp.solve(np.ascontiguousarray(H), np.ascontiguousarray(g), np.ascontiguousarray(A),
                                          bu, bl, sense, primal_tol=1e-10)
        outcome = (qp_common.Outcome.OPTIMAL if exitflag >= 1 else qp_common.Outcome.INFEASIBLE if exitflag == -1
                   else qp_common.Outcome.ERROR)
        extra = {"iterations": int(info.get("iterations", -1)), "tie_break": TIE_BREAKS[tie]}
        sol = qp_common.conclude(form, outcome, x, f"daqp exitflag {exitflag}", fallback=self.params["fallback"],
                                 info=extra)
        return sol

    def _least_violation(self, p: problems.LoadProblem) -> np.ndarray:
        from .qp_common import least_violation

        return least_violation(p, "instance", 1.0, self._limits)

    def solve_batch(self, ps: problems.ProblemSet) -> BatchSolution:
        if self.params["backend"] == "daqp":
            return super().solve_batch(ps)
        if not _warmed:
            warm_up()
        n = len(ps)
        if n == 0:
            return BatchSolution(np.zeros((0, 12)), np.zeros(0, dtype=object))
        try:
            arms = {k: ps.arm_array(k) for k in ("J1", "J2", "bias1", "bias2", "tau_max1", "tau_max2")}
        except problems.ProblemError:  # some instance has no arms, or arms of several shapes
            return super().solve_batch(ps)
        names = ps.names
        starts = np.ones(n, dtype=np.bool_)
        starts[1:] = names[1:] != names[:-1]  # a new trajectory forgets the warm start
        f, eps = np.empty((n, 12)), np.empty((n, 6))
        status, iterations, flags = (np.empty(n, dtype=np.int64) for _ in range(3))
        torque_kernels.solve_torque_batch(
            ps.r1, ps.r2, ps.Y, ps.lower, ps.upper, ps.weights, arms["J1"], arms["J2"], arms["bias1"],
            arms["bias2"], arms["tau_max1"], arms["tau_max2"], self._limits, starts, f, eps, status, iterations, flags)
        info = {"iterations": iterations, "tie_break": np.array([TIE_BREAKS[int(k)] for k in flags], dtype=object)}
        fallback = self._least_violation if self.params["fallback"] == "least-violation" else None
        return kernels.batch_solution(ps, f, eps, status, info, {kernels.INFEASIBLE: _INFEASIBLE, **_FAILED}, fallback)


METHODS = [MinTorque]
