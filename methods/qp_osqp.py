"""``qp-osqp``: the QP of ``methods.qp_common`` on the OSQP Python API directly.

The solver is set up once per problem shape with a fixed sparsity pattern (every entry of L that the
grasp geometry can make non-zero, the identity of the bounds, the dense J_i^T blocks of the joint rows);
each instance only updates the numbers (``update(Px, Ax, l, u)``). Along a trajectory OSQP starts from the
previous solution (``warm_starting``); ``reset`` forgets it. OSQP's default tolerances (1e-3, no polishing) leave
bound violations of up to 0.2 N on these problems, so the default here is ``eps = 1e-6`` with polishing;
the settings that ran are in ``settings()``. On instances with contacts the friction cones are the
inscribed pyramids of ``methods.contacts`` (``facets`` sides); n_i = 0 of a point contact is a row with
``l = u``, which OSQP treats as an equality.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from ldbench import problems

from .base import MethodError, Solution
from .qp_common import COMMON_PARAMETERS, Outcome, QPForm, QPMethod

MAX_ITER = 10000


@functools.lru_cache(maxsize=1)
def status_outcomes() -> dict:
    """OSQP's statuses mapped to outcomes (every ``osqp.SolverStatus``)."""
    from osqp import SolverStatus as S

    return {
        S.OSQP_SOLVED: Outcome.OPTIMAL,
        S.OSQP_SOLVED_INACCURATE: Outcome.INACCURATE,
        S.OSQP_PRIMAL_INFEASIBLE: Outcome.INFEASIBLE,
        S.OSQP_PRIMAL_INFEASIBLE_INACCURATE: Outcome.INACCURATE,
        S.OSQP_DUAL_INFEASIBLE: Outcome.ERROR,          # impossible with diag(w) > 0: numerical trouble
        S.OSQP_DUAL_INFEASIBLE_INACCURATE: Outcome.ERROR,
        S.OSQP_MAX_ITER_REACHED: Outcome.LIMIT,
        S.OSQP_TIME_LIMIT_REACHED: Outcome.LIMIT,
        S.OSQP_NON_CVX: Outcome.ERROR,
        S.OSQP_SIGINT: Outcome.ERROR,
        S.OSQP_UNSOLVED: Outcome.ERROR,
    }


def constraint_pattern(n1: int, n2: int, contact_arm=()) -> np.ndarray:
    """Structural non-zeros of ``A = [L; I_12; blockdiag(J1^T, J2^T); contact rows]`` for every grasp
    geometry and contact frame (bool); ``contact_arm`` is the arm (0, 1) of each contact row, which may
    touch all six components of that arm's f_i."""
    L = np.zeros((6, 12), dtype=bool)
    for c in (0, 6):
        L[np.arange(6), c + np.arange(6)] = True          # the identity blocks of L_i
        L[3:6, c:c + 3] = ~np.eye(3, dtype=bool)          # -skew(r_i)
    C = np.zeros((n1 + n2, 12), dtype=bool)
    C[:n1, :6] = True
    C[n1:, 6:] = True
    K = np.zeros((len(contact_arm), 12), dtype=bool)
    for row, arm in enumerate(contact_arm):
        K[row, 6 * arm:6 * arm + 6] = True
    return np.vstack([L, np.eye(12, dtype=bool), C, K])


class _Prepared:
    """One OSQP solver for one problem shape, with the index map from dense A to its CSC data."""

    def __init__(self, form: QPForm, n1: int, n2: int, settings: dict[str, Any]) -> None:
        import osqp
        import scipy.sparse as sp

        mask = constraint_pattern(n1, n2, form.contact_arm)
        cols, rows = np.nonzero(mask.T)  # column-major order = CSC data order
        self.rows, self.cols = rows, cols
        indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=0))])
        A = sp.csc_matrix((self._A_dense(form)[rows, cols], rows, indptr), shape=mask.shape)
        P = sp.csc_matrix((form.w.copy(), np.arange(12), np.arange(13)), shape=(12, 12))
        l, u = self._bounds(form)
        self.solver = osqp.OSQP()
        self.solver.setup(P, np.zeros(12), A, l, u, **settings)
        self.rho = settings.get("rho", 0.1)  # OSQP's default initial rho, restored by cold()
        self.m = mask.shape[0]

    @staticmethod
    def _A_dense(form: QPForm) -> np.ndarray:
        return np.vstack([form.L, form.G])

    @staticmethod
    def _bounds(form: QPForm) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate([form.Y, form.g_lower]), np.concatenate([form.Y, form.g_upper])

    def solve(self, form: QPForm):
        l, u = self._bounds(form)
        self.solver.update(Px=form.w, Ax=self._A_dense(form)[self.rows, self.cols], l=l, u=u)
        return self.solver.solve(raise_error=False)

    def cold(self) -> None:
        self.solver.warm_start(x=np.zeros(12), y=np.zeros(self.m))
        self.solver.update_settings(rho=self.rho)


class QPOSQP(QPMethod):
    name = "qp-osqp"
    summary = "QP min-norm with force/joint-torque limits on the OSQP API (ADMM, polished), warm-started"
    parameters = {**COMMON_PARAMETERS, "eps": 1e-6, "polish": True}
    capabilities = frozenset({"force_limits", "torque_limits", "weights", "infeasibility", "warm_start", "contacts"})
    requires = ("osqp",)

    def check_parameters(self) -> None:
        super().check_parameters()
        eps = self.params["eps"]
        if not (np.isfinite(eps) and 0 < eps < 1):
            raise MethodError(f"{self.name}: parameter eps={eps!r} breaks the rule 0 < eps < 1")

    def osqp_settings(self) -> dict[str, Any]:
        """The settings passed to OSQP's setup."""
        eps = self.params["eps"]
        return {"eps_abs": eps, "eps_rel": eps, "polishing": bool(self.params["polish"]), "polish_refine_iter": 3,
                "max_iter": MAX_ITER, "warm_starting": True, "adaptive_rho": True, "verbose": False}

    def settings(self) -> dict[str, Any]:
        out = super().settings()
        out.update({f"osqp.{k}": v for k, v in self.osqp_settings().items() if k != "verbose"})
        return out

    def _shape(self, p: problems.LoadProblem) -> tuple:
        if self.params["torque_limits"] and p.arms is not None:
            return p.arms.dofs
        return (0, 0)

    def _get(self, p: problems.LoadProblem, form: QPForm) -> _Prepared:
        dofs = self._shape(p)
        key = (dofs, tuple(form.contact_arm))
        prepared = self._prepared.get(key)
        if prepared is None:
            prepared = self._prepared[key] = _Prepared(form, *dofs, self.osqp_settings())
        return prepared

    def prepare(self, p: problems.LoadProblem) -> None:
        self.warm_phase_one()
        self._get(p, self.formulate(p))

    def reset(self) -> None:
        for prepared in self._prepared.values():
            prepared.cold()

    def solve(self, p: problems.LoadProblem) -> Solution:
        form = self.formulate(p)
        res = self._get(p, form).solve(form)
        info = res.info
        outcome = status_outcomes().get(info.status_val, Outcome.ERROR)
        details = {"iterations": int(info.iter), "solve_time": float(info.run_time),
                   "polish": int(info.status_polish), "rho_updates": int(info.rho_updates)}
        if outcome is Outcome.OPTIMAL and self.params["polish"] and info.status_polish != 1:
            details["unpolished"] = True
        return self.conclude(form, outcome, res.x, info.status, details)


METHODS = [QPOSQP]
