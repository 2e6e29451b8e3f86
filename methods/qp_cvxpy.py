"""``qp-cvxpy``: the QP of ``methods.qp_common`` modelled in cvxpy.

The problem is built once per problem shape (which limits are finite, how many joint rows) as a
DPP-parametrised cvxpy problem: L, Y, the square roots of the weights, the finite limits and the joint
rows are ``cvxpy.Parameter``s, so a new instance only sets parameter values and cvxpy reuses its
compiled parameter-to-solver-data map. ``info`` separates cvxpy's compile time (``compile_time``) from the
solver's own time (``solver_time``).

``solver`` is any QP-capable solver cvxpy has installed; each runs with the accuracy settings in
``SOLVER_SETTINGS`` (settings() reports them).

On instances with contacts (``methods.contacts``) ``cone="soc"`` keeps each friction cone as the
second-order cone ``|(t1 . F_i, t2 . F_i)| <= mu n . F_i``, so the problem is an SOCP whose optimum is the
exact conic one; it needs a solver with second-order cones (CLARABEL, the default, or SCS).
``cone="pyramid"`` takes the inscribed pyramid with ``facets`` sides instead, a QP like that of the other
QP families. ``cone="auto"`` (the default) is "soc" for a solver with second-order cones and "pyramid"
for a QP-only one, so ``qp-cvxpy`` solves the exact cone and ``qp-cvxpy[solver=OSQP]`` the pyramid.
Rows whose two limits coincide (n_i = 0 of a point contact) are equality constraints.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ldbench import problems

from .base import MethodError, Solution
from .contacts import CONES
from .qp_common import COMMON_PARAMETERS, Outcome, QPForm, QPMethod

SOLVER_GRID = ("CLARABEL", "OSQP", "PIQP", "PROXQP", "DAQP", "HIGHS", "SCS")

# Accuracy settings per cvxpy solver (passed as solver options), chosen so that each meets 1e-6 N /
# 1e-6 N·m of the reference optimum on the random set or is reported as failed. The iteration limit of
# HiGHS bounds its QP solver, which otherwise can run for minutes on badly scaled instances.
SOLVER_SETTINGS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10},
    "OSQP": {"eps_abs": 1e-6, "eps_rel": 1e-6, "polishing": True, "max_iter": 10000},
    "PIQP": {"eps_abs": 1e-10, "eps_rel": 1e-12, "check_duality_gap": True, "eps_duality_gap_abs": 1e-10,
             "eps_duality_gap_rel": 1e-12},
    "PROXQP": {"eps_abs": 1e-9, "eps_rel": 0.0},
    # The cost is positive definite; without eps_prox = 0 cvxpy picks DAQP's proximal mode (1e-5) whenever
    # its Cholesky test fails on badly scaled weights, and that answers up to 0.7 N off the optimum.
    "DAQP": {"primal_tol": 1e-9, "eps_prox": 0.0},
    "HIGHS": {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9, "qp_regularization_value": 0.0,
              "qp_iteration_limit": 10000},
    "SCS": {"eps_abs": 1e-11, "eps_rel": 1e-11, "max_iters": 200000},
}


# The second-order cone programs of contact grasps (cone="soc") run with their own settings. CLARABEL at the
# QP settings (1e-12) stops "AlmostSolved" (optimal_inaccurate, so failed) on a fifth of palms-random and
# is still up to 4.9e-6 N off where it solves; at 1e-10 it solves all but 1 of 57, within 9.0e-5 N of the certified
# optimum (median 9e-10 N): on optima where several contact conditions are active at once an interior
# point converges in f like the square root of its gap. SCS keeps its QP settings (within 2e-9 N where it
# converges).
SOCP_SETTINGS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "tol_ktratio": 1e-8},
}


def qp_capable_solvers() -> list[str]:
    """Installed cvxpy solvers that accept this QP: QP solvers and conic solvers with second-order cones."""
    import cvxpy as cp
    from cvxpy.reductions.solvers import defines

    out = []
    for name in cp.installed_solvers():
        if name in defines.QP_SOLVERS:
            out.append(name)
        elif name in defines.SOLVER_MAP_CONIC and cp.SOC in defines.SOLVER_MAP_CONIC[name].SUPPORTED_CONSTRAINTS:
            out.append(name)
    return out


def socp_capable_solvers() -> list[str]:
    """Installed cvxpy solvers that take second-order cones (for ``cone="soc"``)."""
    import cvxpy as cp
    from cvxpy.reductions.solvers import defines

    return [name for name in cp.installed_solvers() if name in defines.SOLVER_MAP_CONIC
            and cp.SOC in defines.SOLVER_MAP_CONIC[name].SUPPORTED_CONSTRAINTS]


def _outcome(status: str) -> Outcome:
    import cvxpy.settings as cp

    return {
        cp.OPTIMAL: Outcome.OPTIMAL,
        cp.OPTIMAL_INACCURATE: Outcome.INACCURATE,
        cp.INFEASIBLE: Outcome.INFEASIBLE,
        cp.INFEASIBLE_OR_UNBOUNDED: Outcome.INFEASIBLE,  # unboundedness is impossible with diag(w) > 0
        cp.INFEASIBLE_INACCURATE: Outcome.INACCURATE,
        cp.USER_LIMIT: Outcome.LIMIT,
    }.get(status, Outcome.ERROR)


class _Model:
    """The DPP problem for one shape: finite lower/upper bounds and joint rows fixed, numbers parametrised."""

    def __init__(self, form: QPForm) -> None:
        import cvxpy as cp

        equal = form.equal
        self.eq_idx = np.flatnonzero(equal)
        self.lo_idx = np.flatnonzero(np.isfinite(form.g_lower) & ~equal)
        self.hi_idx = np.flatnonzero(np.isfinite(form.g_upper) & ~equal)
        self.f = f = cp.Variable(12, name="f")
        self.sqrt_w = cp.Parameter(12, nonneg=True, name="sqrt_w")
        self.L = cp.Parameter((6, 12), name="L")
        self.Y = cp.Parameter(6, name="Y")
        constraints = [self.L @ f == self.Y]
        self.C = cp.Parameter(form.C.shape, name="C") if form.C.shape[0] else None
        rows = f if self.C is None else cp.hstack([f, self.C @ f])
        self.lo = cp.Parameter(self.lo_idx.size, name="lower") if self.lo_idx.size else None
        self.hi = cp.Parameter(self.hi_idx.size, name="upper") if self.hi_idx.size else None
        self.eq = cp.Parameter(self.eq_idx.size, name="equal") if self.eq_idx.size else None
        if self.lo is not None:
            constraints.append(rows[self.lo_idx] >= self.lo)
        if self.hi is not None:
            constraints.append(rows[self.hi_idx] <= self.hi)
        if self.eq is not None:
            constraints.append(rows[self.eq_idx] == self.eq)
        # friction cones |A[1:] f| <= A[0] f, one (3, 12) parameter each
        self.cones = [cp.Parameter((3, 12), name=f"cone{k}") for k in range(len(form.cones))]
        constraints += [cp.SOC(A[0] @ f, A[1:] @ f) for A in self.cones]
        self.problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(cp.multiply(self.sqrt_w, f))), constraints)
        if not self.problem.is_dpp():  # pragma: no cover - a modelling error, not a runtime condition
            raise MethodError("qp-cvxpy: the parametrised QP is not DPP")

    def set(self, form: QPForm) -> None:
        self.sqrt_w.value = np.sqrt(form.w)
        self.L.value = form.L
        self.Y.value = form.Y
        if self.C is not None:
            self.C.value = form.C
        if self.lo is not None:
            self.lo.value = form.g_lower[self.lo_idx]
        if self.hi is not None:
            self.hi.value = form.g_upper[self.hi_idx]
        if self.eq is not None:
            self.eq.value = form.g_upper[self.eq_idx]
        for param, A in zip(self.cones, form.cones):
            param.value = A


class QPCvxpy(QPMethod):
    name = "qp-cvxpy"
    summary = ("QP min-norm with force/joint-torque limits, DPP-parametrised in cvxpy; solver in "
               + ", ".join(SOLVER_GRID))
    parameters = {**COMMON_PARAMETERS, "solver": "CLARABEL", "cone": "auto"}
    capabilities = frozenset({"force_limits", "torque_limits", "weights", "infeasibility", "contacts"})
    requires = ("cvxpy",)
    solver_distributions = ("clarabel", "osqp", "piqp", "proxsuite", "daqp", "highspy", "scs")

    def check_parameters(self) -> None:
        super().check_parameters()
        solver = str(self.params["solver"]).upper()
        accepted = qp_capable_solvers()
        if solver not in accepted:
            raise MethodError(f"{self.name}: parameter solver={self.params['solver']!r} is not a QP-capable "
                              f"solver installed for cvxpy; installed: {', '.join(accepted)}")
        self.params["solver"] = solver
        if self.params["cone"] not in ("auto", *CONES):
            raise MethodError(f"{self.name}: parameter cone={self.params['cone']!r} is unknown; accepted: "
                              f"auto, {', '.join(CONES)}")
        self._cone = self.params["cone"]
        if self._cone == "auto":
            self._cone = "soc" if solver in socp_capable_solvers() else "pyramid"
        elif self._cone == "soc" and solver not in socp_capable_solvers():
            raise MethodError(f"{self.name}: parameter cone='soc' needs a solver with second-order cones; "
                              f"solver={solver!r} has none (installed: {', '.join(socp_capable_solvers())}; "
                              f"or cone='pyramid')")

    def cone(self) -> str:
        return self._cone

    def solver_options(self, conic: bool = False) -> dict[str, Any]:
        """The solver's options; ``conic``: for a problem with second-order cones (contacts, cone="soc")."""
        solver = self.params["solver"]
        if conic and solver in SOCP_SETTINGS:
            return dict(SOCP_SETTINGS[solver])
        return dict(SOLVER_SETTINGS.get(solver, {}))

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update({f"{self.params['solver']}.{k}": v for k, v in self.solver_options().items()})
        if self._cone == "soc" and self.params["solver"] in SOCP_SETTINGS:
            out.update({f"{self.params['solver']}.socp.{k}": v for k, v in self.solver_options(True).items()})
        return out

    def _model(self, form: QPForm) -> _Model:
        key = form.shape_key()
        model = self._prepared.get(key)
        if model is None:
            model = self._prepared[key] = _Model(form)
        return model

    def prepare(self, p: problems.LoadProblem) -> None:
        """Build and compile the problem for p's shape (the first solve compiles; later ones reuse it)."""
        self.warm_phase_one()
        form = self.formulate(p)
        model = self._model(form)
        if model.problem.compilation_time is None:
            model.set(form)
            self._run(model)

    def _run(self, model: _Model):
        import cvxpy as cp

        try:
            model.problem.solve(solver=self.params["solver"], warm_start=False,
                                **self.solver_options(conic=bool(model.cones)))
        except cp.error.SolverError as exc:
            return None, f"SolverError: {exc}"
        return model.f.value, model.problem.status

    def solve(self, p: problems.LoadProblem) -> Solution:
        form = self.formulate(p)
        model = self._model(form)
        model.set(form)
        start = time.perf_counter()
        x, status = self._run(model)
        total = time.perf_counter() - start
        stats = model.problem.solver_stats
        info = {"cvxpy_time": total, "compile_time": model.problem.compilation_time,
                "solver_time": getattr(stats, "solve_time", None), "iterations": getattr(stats, "num_iters", None)}
        info = {k: float(v) for k, v in info.items() if v is not None}
        if x is None and status.startswith("SolverError"):
            return self.conclude(form, Outcome.ERROR, None, status, info)
        return self.conclude(form, _outcome(status), x, status, info)


METHODS = [QPCvxpy]
