"""``qp-qpsolvers``: the QP of ``methods.qp_common`` through qpsolvers, one backend per configuration.

``solver`` is any of ``qpsolvers.available_solvers``; the grid of the suite is ``SOLVER_GRID``. Every
backend runs with the explicit accuracy settings in ``BACKEND_SETTINGS`` (qpsolvers' defaults leave
proxqp at 1e-3 and osqp at 1e-3 without polishing, far from the 1e-6 N the suite asks for); the settings
that ran are in ``settings()``.

qpsolvers reports only ``found`` (True/False) for daqp, quadprog and highs and drops the backend's reason.
For clarabel, osqp, proxqp and piqp the backend's own status is read from ``extras`` and mapped; quadprog
not finding a solution means inconsistent constraints (its only failure with a positive definite cost).
A ``found`` answer is still checked (residual, limits) before it counts as solved, and "not found" is
``infeasible`` only when a phase-one LP confirms it (``methods.qp_common.conclude``).

On instances with contacts the friction cones are the inscribed pyramids of ``methods.contacts``
(``facets`` sides), rows of ``G f <= h``; n_i = 0 of a point contact joins the equality rows ``A f = b``,
less the rows that depend on the others (two point contacts leave ``[L; n_1 = 0; n_2 = 0]`` with rank 11,
and quadprog stops on dependent equalities with "constraints are inconsistent"). A dependent row left out
is implied by the others where they are consistent; inconsistent equality rows (two point contacts asked
for a moment about the line through them) are reported to ``conclude`` as an infeasibility claim, which
the phase one then checks as always.

No warm start: qpsolvers builds a new backend object on every call, so there is no previous solve to
start from (and proxsuite must not be asked to warm start an object that has not solved yet).
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

import numpy as np

from ldbench import problems

from .base import MethodError, Solution
from .qp_common import COMMON_PARAMETERS, Outcome, QPForm, QPMethod, independent_rows

SOLVER_GRID = ("daqp", "quadprog", "proxqp", "clarabel", "piqp", "osqp", "highs")
# Names people use for a backend that qpsolvers spells differently.
ALIASES = {"proxsuite": "proxqp", "highspy": "highs"}
SPARSE_BACKENDS = frozenset({"clarabel", "osqp", "highs", "scs"})

# Accuracy settings per backend, chosen so that every backend meets 1e-6 N / 1e-6 N·m of the reference
# optimum on the random set (tests/test_qp_methods.py); a backend not listed runs with its defaults.
# HiGHS's iteration limit bounds its QP solver, which otherwise can run for minutes on badly scaled
# instances (lengths in mm).
BACKEND_SETTINGS: dict[str, dict[str, Any]] = {
    "daqp": {"primal_tol": 1e-9},
    "quadprog": {},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 1000},
    "clarabel": {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12, "tol_ktratio": 1e-10},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-12, "check_duality_gap": True, "eps_duality_gap_abs": 1e-10,
             "eps_duality_gap_rel": 1e-12},
    "osqp": {"eps_abs": 1e-6, "eps_rel": 1e-6, "polishing": True, "max_iter": 10000},
    "highs": {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9, "qp_regularization_value": 0.0,
              "qp_iteration_limit": 10000, "output_flag": False},
}


_HIGHS_BANNER_SHOWN = False


def _swallow_highs_banner() -> None:
    """HiGHS writes its banner to the process's stdout (file descriptor 1, below Python) the first time a
    solver object is made, whatever its options; make that first object with fd 1 pointed at devnull."""
    global _HIGHS_BANNER_SHOWN
    if _HIGHS_BANNER_SHOWN:
        return
    import highspy

    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            highspy.Highs()
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    _HIGHS_BANNER_SHOWN = True


def available_backends() -> list[str]:
    import qpsolvers

    return list(qpsolvers.available_solvers)


# Backends whose status qpsolvers keeps in ``extras``: (extras key, attribute of it holding the status or
# None, status name -> outcome). A name not listed is an error.
_NAMED_STATUSES = {
    "clarabel": ("status", None, {
        "PrimalInfeasible": Outcome.INFEASIBLE,
        "AlmostSolved": Outcome.INACCURATE, "AlmostPrimalInfeasible": Outcome.INACCURATE,
        "AlmostDualInfeasible": Outcome.INACCURATE, "InsufficientProgress": Outcome.INACCURATE,
        "MaxIterations": Outcome.LIMIT, "MaxTime": Outcome.LIMIT,
    }),
    "proxqp": ("info", "status", {
        "PROXQP_PRIMAL_INFEASIBLE": Outcome.INFEASIBLE,
        "PROXQP_MAX_ITER_REACHED": Outcome.LIMIT,
        "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": Outcome.INACCURATE,
    }),
    "piqp": ("info", "status", {
        "PIQP_PRIMAL_INFEASIBLE": Outcome.INFEASIBLE,
        "PIQP_MAX_ITER_REACHED": Outcome.LIMIT,
    }),
}


def _outcome_from_extras(solver: str, solution) -> tuple[Outcome, str]:
    """The outcome of a backend that qpsolvers says it did not solve, from what qpsolvers keeps of it."""
    extras = solution.extras or {}
    if solver in _NAMED_STATUSES and _NAMED_STATUSES[solver][0] in extras:
        key, attribute, outcomes = _NAMED_STATUSES[solver]
        raw = extras[key] if attribute is None else getattr(extras[key], attribute)
        status = str(raw)
        return outcomes.get(status.rsplit(".", 1)[-1], Outcome.ERROR), status
    if solver == "osqp" and "info" in extras:
        from .qp_osqp import status_outcomes

        info = extras["info"]
        return status_outcomes().get(info.status_val, Outcome.ERROR), str(info.status)
    if solver == "quadprog":
        # With a positive definite cost, Goldfarb-Idnani stops without a solution only when the constraints
        # are inconsistent; qpsolvers swallows that ValueError ("... no solution") and warns on any other.
        return Outcome.INFEASIBLE, "not found (quadprog: constraints inconsistent)"
    return Outcome.UNKNOWN, "not found (qpsolvers keeps no reason for this backend)"


class QPQpsolvers(QPMethod):
    name = "qp-qpsolvers"
    summary = ("QP min-norm with force/joint-torque limits through qpsolvers; solver in "
               + ", ".join(SOLVER_GRID))
    parameters = {**COMMON_PARAMETERS, "solver": "daqp"}
    capabilities = frozenset({"force_limits", "torque_limits", "weights", "infeasibility", "contacts"})
    requires = ("qpsolvers",)
    solver_distributions = ("daqp", "quadprog", "proxsuite", "clarabel", "piqp", "osqp", "highspy", "scs")

    def check_parameters(self) -> None:
        super().check_parameters()
        solver = ALIASES.get(self.params["solver"], self.params["solver"])
        installed = available_backends()
        if solver not in installed:
            raise MethodError(f"{self.name}: parameter solver={self.params['solver']!r} is not an installed "
                              f"qpsolvers backend; installed: {', '.join(installed)}")
        self.params["solver"] = solver

    def backend_settings(self) -> dict[str, Any]:
        return dict(BACKEND_SETTINGS.get(self.params["solver"], {}))

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update({f"{self.params['solver']}.{k}": v for k, v in self.backend_settings().items()})
        return out

    def prepare(self, p: problems.LoadProblem) -> None:
        """Nothing to build (qpsolvers makes a new backend object per call); imports the backend."""
        import qpsolvers  # noqa: F401 - the import cost stays out of the timed region

        self.warm_phase_one()

        if self.params["solver"] == "highs":
            _swallow_highs_banner()

    def _problem(self, form: QPForm):
        import qpsolvers
        import scipy.sparse as sp

        finite_lo, finite_hi = np.isfinite(form.g_lower), np.isfinite(form.g_upper)
        box_lo, box_hi = finite_lo[:12], finite_hi[:12]
        lb = ub = None
        G_rows, h = [], []
        if box_lo.all() and box_hi.all():
            lb, ub = form.lower, form.upper
        else:  # some bounds infinite: the finite ones become rows of G f <= h
            eye = np.eye(12)
            G_rows += [eye[box_hi], -eye[box_lo]]
            h += [form.upper[box_hi], -form.lower[box_lo]]
        C = form.C
        equal = form.equal[12:]  # rows with lower == upper (n_i = 0 of a point contact) join A f = b
        jh, jl = finite_hi[12:] & ~equal, finite_lo[12:] & ~equal
        G_rows += [C[jh], -C[jl]]
        h += [form.c_upper[jh], -form.c_lower[jl]]
        G = np.vstack(G_rows) if G_rows else np.zeros((0, 12))
        hv = np.concatenate(h) if h else np.zeros(0)
        if G.shape[0] == 0:
            G = hv = None
        # presolve: n_i = 0 of two point contacts is dependent on L f = Y (rank 11); keep independent rows
        keep, consistent = independent_rows(form, 12 + np.flatnonzero(equal))
        A = np.vstack([form.L, C[equal][keep]])
        b = np.concatenate([form.Y, form.c_upper[equal][keep]])
        P = np.diag(form.w)
        if self.params["solver"] in SPARSE_BACKENDS:
            P, A = sp.csc_matrix(P), sp.csc_matrix(A)
            G = None if G is None else sp.csc_matrix(G)
        return qpsolvers.Problem(P, np.zeros(12), G, hv, A, b, lb, ub), consistent

    def solve(self, p: problems.LoadProblem) -> Solution:
        import qpsolvers

        form = self.formulate(p)
        solver = self.params["solver"]
        if solver == "highs" and not _HIGHS_BANNER_SHOWN:  # solve without prepare (e.g. a fresh worker)
            _swallow_highs_banner()
        problem, consistent = self._problem(form)
        if not consistent:  # the equality rows alone admit no f; the phase one confirms it
            return self.conclude(form, Outcome.INFEASIBLE, None, "equality rows inconsistent (presolve)")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                sol = qpsolvers.solve_problem(problem, solver=solver, **self.backend_settings())
            except Exception as exc:  # noqa: BLE001 - whatever a backend raises is its failure on this instance
                return self.conclude(form, Outcome.ERROR, None, f"{type(exc).__name__}: {exc}")
        info: dict[str, Any] = {}
        if getattr(sol, "solve_time", None) is not None:
            info["solve_time"] = float(sol.solve_time)
        backend_warning = [str(w.message) for w in caught if "raised" in str(w.message)]
        if sol.found:
            return self.conclude(form, Outcome.OPTIMAL, sol.x, "found", info)
        if backend_warning:
            return self.conclude(form, Outcome.ERROR, sol.x, backend_warning[0], info)
        outcome, raw = _outcome_from_extras(solver, sol)
        return self.conclude(form, outcome, sol.x, raw, info)


METHODS = [QPQpsolvers]
