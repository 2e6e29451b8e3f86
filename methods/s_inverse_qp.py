"""``s-inverse-qp``: the exact limit-aware load distribution, solved in the paper's eps-space.

Every wrench that gives the object its motion is ``f = Phi Y + Psi eps`` (eq. 14); with the proposed M
(eqs. 20, 22) ``Phi = [c1 inv(L1); c2 inv(L2)]`` and ``Psi = [-inv(L1); inv(L2)]``. The six components of
eps are exactly the freedom left once the motion is fixed, so the minimum-norm distribution under the
bounds on f and (with arms, ``torque_limits=True``) the joint-torque limits
``-tau_max_i <= bias_i + J_i^T f_i <= tau_max_i`` (eq. 1) is a QP in eps with six unknowns and no equality
constraints::

    minimise 1/2 (Phi Y + Psi eps)^T W (Phi Y + Psi eps)   subject to the limits, as rows in eps.

It is solved exactly by a dual active-set method (Goldfarb-Idnani) compiled with numba
(``ldbench.methods._eps_qp``). ``L f = Y`` holds to rounding by construction (``L Phi = I``, ``L Psi = 0``). The
optimal f does not depend on c1, which only moves the particular solution ``Phi Y`` and therefore eps.
Along a trajectory each solve starts from the previous active set (``reset`` forgets it); the answer is
recomputed from the final active set alone, so a warm start changes the work, not the answer.

On instances with contacts the friction cones are the inscribed pyramids of ``methods.contacts``
(``facets`` sides, default 8), with the contact rows of ``methods.qp_common.formulate`` (and, with arms,
its joint rows) passed to the kernel as further rows on f (``_eps_qp.solve_rows``): the same active-set
method with more rows, not a second solver.

Statuses: ``solved`` at the optimum; ``infeasible`` when the method certifies that no f meets the limits
(f is NaN, or the least-violation wrench of ``ldbench.methods.qp_common`` with ``fallback="least-violation"``);
``failed`` if the iteration cap is reached (not seen on any built-in set).
"""

from __future__ import annotations

import math
import operator
import time

import numpy as np

from ldbench import problems

from ldbench.problems.contact import DEFAULT_FACETS

from . import _eps_qp as kernels
from . import qp_common
from .base import BatchSolution, Method, MethodError, Solution
from .weights import check_weights, resolve_weights, resolve_weights_batch

FALLBACKS = ("none", "least-violation")
_SOLVED = "solved"
_FAILURE_MESSAGES = {
    kernels.ITERATION_LIMIT: "dual active-set method stopped at its iteration cap",
    kernels.NOT_CONVEX: "Psi^T W Psi is not positive definite (weights must be > 0)",
}
_INFEASIBLE_MESSAGE = ("certified infeasible: a violated limit admits neither a primal step nor a bounded "
                       "dual step (no f with L f = Y meets the limits)")


_arms_of = operator.attrgetter("arms")


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


# A LoadProblem stores its arrays as read-only, C-contiguous float64 copies (problems.instance), so the
# box kernel always sees one argument signature. Calling that signature's compiled entry point directly
# skips numba's per-call type resolution, which costs about as much as the whole solve at this size.
_box_entry = None


def _box_kernel():
    global _box_entry
    if _box_entry is None:
        state = np.zeros(kernels.STATE_SIZE, dtype=np.int64)
        z3, z6, w = _frozen(np.zeros(3)), _frozen(np.zeros(6)), _frozen(np.ones(12))
        lo, hi = _frozen(np.full(12, -np.inf)), _frozen(np.full(12, np.inf))
        args = (z3, z3, z6, lo, hi, w, 0.5, state, np.empty(12), np.empty(6))
        kernels.solve_box(*args)
        from numba import typeof

        try:
            _box_entry = kernels.solve_box.overloads[tuple(typeof(a) for a in args)].entry_point
        except (AttributeError, KeyError):  # another numba layout of its dispatcher: take the normal path
            _box_entry = kernels.solve_box
    return _box_entry


_KERNELS = (kernels.solve_box, kernels.solve_arms, kernels.solve_box_batch, kernels.solve_arms_batch,
            kernels.solve_rows, kernels.solve_rows_batch)
_compile_seconds: float | None = None


def _call_every_kernel() -> None:
    p = problems.LoadProblem(mass=1.0, inertia=np.eye(3) * 0.1, r1=[0.1, 0, 0], r2=[-0.1, 0, 0],
                             lower=np.full(12, -100.0), upper=np.full(12, 100.0))
    arms = problems.Arms(J1=np.eye(6), J2=np.eye(6), bias1=np.zeros(6), bias2=np.zeros(6),
                         tau_max1=np.full(6, 100.0), tau_max2=np.full(6, 100.0))
    contacts = (problems.Contact([1.0, 0.0, 0.0], 0.5), problems.Contact([-1.0, 0.0, 0.0], 0.5))
    method = SInverseQP()
    for q in (p, p.replace(arms=arms), p.replace(contacts=contacts)):
        method.solve(q)
        method.solve_batch(problems.ProblemSet("warm-up", [q]))


def warm_up() -> float:
    """Load (or compile, the first time: numba ``cache=True``) every kernel; returns the seconds that the
    first warm-up of this process took (later calls do nothing and return the same number). Every solve
    of this module calls it first, so the kernels are ready however the method is reached."""
    global _compile_seconds, _box_entry
    if _compile_seconds is not None:
        return _compile_seconds
    t0 = time.perf_counter()
    _compile_seconds = math.nan  # solves inside the warm-up must not start another one
    try:
        try:
            _call_every_kernel()
        except ModuleNotFoundError:
            # numba's cache holds kernels compiled while this module had another import name (an older
            # layout of the package); they cannot be loaded, so drop those entries and compile afresh.
            from numba.core.registry import CPUDispatcher

            for kernel in vars(kernels).values():
                if isinstance(kernel, CPUDispatcher):
                    kernel._cache.flush()
            _box_entry = None
            _call_every_kernel()
    except BaseException:
        _compile_seconds = None
        raise
    _compile_seconds = time.perf_counter() - t0
    return _compile_seconds


def kernel_cache_misses() -> int:
    """How many of the compiled kernels this process had to compile rather than load from numba's cache
    (0 after a warm-up that found every kernel cached)."""
    return sum(sum(k.stats.cache_misses.values()) for k in _KERNELS)


class SInverseQP(Method):
    name = "s-inverse-qp"
    summary = "exact limit-aware QP in the paper's eps-space (eq. 14): 6 unknowns, dual active set, numba"
    parameters = {"c1": 0.5, "weights": "instance", "length": 1.0, "torque_limits": True, "fallback": "none",
                  "facets": DEFAULT_FACETS}
    parameter_types = {"weights": (str, np.ndarray)}
    capabilities = frozenset({"force_limits", "torque_limits", "weights", "warm_start", "batch", "infeasibility",
                              "contacts"})
    requires = ("numba",)

    def check_parameters(self) -> None:
        c1 = self.params["c1"]
        if not 0.0 <= c1 <= 1.0:
            raise MethodError(f"s-inverse-qp: parameter c1={c1!r} breaks eq. 21 of the paper "
                              f"(c1 + c2 = 1 with 0 <= c1, c2 <= 1, so 0 <= c1 <= 1)")
        check_weights(self.name, self.params["weights"], self.params["length"])
        if self.params["fallback"] not in FALLBACKS:
            raise MethodError(f"s-inverse-qp: parameter fallback={self.params['fallback']!r} is unknown; "
                              f"accepted: {', '.join(FALLBACKS)}")
        weights = self.params["weights"]
        self._weights = None if isinstance(weights, str) and weights == "instance" else \
            _frozen(resolve_weights(weights, self.params["length"], None))
        qp_common.check_facets(self.name, self.params["facets"])
        self._c1 = float(c1)
        self._torque = bool(self.params["torque_limits"])
        self._state = np.zeros(kernels.STATE_SIZE, dtype=np.int64)

    def reset(self) -> None:
        self._state[0] = 0

    @staticmethod
    def warm_up() -> None:
        warm_up()

    def contact_facets(self) -> int:
        return self.params["facets"]

    def _rows(self, p: problems.LoadProblem) -> qp_common.QPForm:
        """The joint and contact rows of an instance with contacts, on f (``methods.qp_common``)."""
        return qp_common.formulate(p, self.params["weights"], self.params["length"], self._torque, "pyramid",
                                   self.params["facets"])

    def prepare(self, p: problems.LoadProblem) -> None:
        warm_up()

    def solve(self, p: problems.LoadProblem) -> Solution:
        if _compile_seconds is None:
            warm_up()
        f = np.empty(12)
        eps = np.empty(6)
        w = p.weights if self._weights is None else self._weights
        arms = p.arms
        if p.contacts is not None:
            form = self._rows(p)
            code = kernels.solve_rows(p.r1, p.r2, p.Y, p.lower, p.upper, form.w, self._c1, form.G[12:],
                                      form.g_lower[12:], form.g_upper[12:], self._state, f, eps)
        elif arms is not None and self._torque:
            code = kernels.solve_arms(p.r1, p.r2, p.Y, p.lower, p.upper, w, self._c1, arms.J1, arms.J2,
                                      arms.bias1, arms.bias2, arms.tau_max1, arms.tau_max2, self._state, f, eps)
        elif isinstance(p, problems.LoadProblem):
            code = (_box_entry or _box_kernel())(p.r1, p.r2, p.Y, p.lower, p.upper, w, self._c1, self._state, f, eps)
        else:
            code = kernels.solve_box(p.r1, p.r2, p.Y, p.lower, p.upper, w, self._c1, self._state, f, eps)
        if code & 3 == kernels.SOLVED:
            return Solution(f, _SOLVED, eps, "", {"iterations": code >> 2})
        return self._unsolved(p, code & 3, code >> 2)

    def _unsolved(self, p: problems.LoadProblem, status: int, iterations: int) -> Solution:
        if status == kernels.INFEASIBLE:
            if self.params["fallback"] == "least-violation":
                return Solution(self._least_violation(p), "infeasible", None,
                                _INFEASIBLE_MESSAGE + "; f is the least-violation wrench", {"iterations": iterations})
            return Solution.failure("infeasible", _INFEASIBLE_MESSAGE, iterations=iterations)
        return Solution.failure("failed", _FAILURE_MESSAGES[status], iterations=iterations)

    def _least_violation(self, p: problems.LoadProblem) -> np.ndarray:
        from .qp_common import least_violation

        return least_violation(p, self.params["weights"], self.params["length"], self._torque, self.params["facets"])

    def solve_batch(self, ps: problems.ProblemSet) -> BatchSolution:
        if _compile_seconds is None:
            warm_up()
        n = len(ps)
        if n == 0:
            return BatchSolution(np.zeros((0, 12)), np.zeros(0, dtype=object))
        if ps.has_contacts:
            return self._solve_rows_batch(ps)
        # a set kept as columns has arms on every instance or on none (no instance view is made here)
        with_arms = self._torque and (ps.has_arms if ps.columns is not None else any(map(_arms_of, ps.problems)))
        if with_arms:
            try:
                arrays = [ps.arm_array(k) for k in ("J1", "J2", "bias1", "bias2", "tau_max1", "tau_max2")]
            except problems.ProblemError:  # arms missing on some instances or of several shapes
                return super().solve_batch(ps)
        names = ps.names
        starts = np.ones(n, dtype=np.bool_)
        starts[1:] = names[1:] != names[:-1]  # a new trajectory forgets the warm start
        if self._weights is None:
            w = ps.weights
        else:
            w = resolve_weights_batch(self.params["weights"], self.params["length"], ps)
            w.setflags(write=False)  # the same argument types as ps.weights: one compiled signature
        c1 = np.full(n, self._c1)
        f = np.empty((n, 12))
        eps = np.empty((n, 6))
        status = np.empty(n, dtype=np.int64)
        iterations = np.empty(n, dtype=np.int64)
        if with_arms:
            kernels.solve_arms_batch(ps.r1, ps.r2, ps.Y, ps.lower, ps.upper, w, c1, *arrays, starts,
                                     f, eps, status, iterations)
        else:
            kernels.solve_box_batch(ps.r1, ps.r2, ps.Y, ps.lower, ps.upper, w, c1, starts, f, eps, status, iterations)
        return self._finish(ps, f, eps, status, iterations)

    def _solve_rows_batch(self, ps: problems.ProblemSet) -> BatchSolution:
        """A set with contacts: every instance's rows on f stacked (one row count), else one by one."""
        forms = [self._rows(p) for p in ps]
        if any(p.contacts is None for p in ps) or len({form.G.shape for form in forms}) != 1:
            return super().solve_batch(ps)
        n = len(ps)
        names = ps.names
        starts = np.ones(n, dtype=np.bool_)
        starts[1:] = names[1:] != names[:-1]
        D = np.ascontiguousarray(np.stack([form.G[12:] for form in forms]))
        lo = np.ascontiguousarray(np.stack([form.g_lower[12:] for form in forms]))
        hi = np.ascontiguousarray(np.stack([form.g_upper[12:] for form in forms]))
        w = np.ascontiguousarray(np.stack([form.w for form in forms]))
        f, eps = np.empty((n, 12)), np.empty((n, 6))
        status, iterations = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        kernels.solve_rows_batch(np.asarray(ps.r1), np.asarray(ps.r2), np.asarray(ps.Y), np.asarray(ps.lower),
                                 np.asarray(ps.upper), w, np.full(n, self._c1), D, lo, hi, starts, f, eps,
                                 status, iterations)
        return self._finish(ps, f, eps, status, iterations)

    def _finish(self, ps: problems.ProblemSet, f, eps, status, iterations) -> BatchSolution:
        fallback = self._least_violation if self.params["fallback"] == "least-violation" else None
        return kernels.batch_solution(ps, f, eps, status, {"iterations": iterations},
                                      {kernels.INFEASIBLE: _INFEASIBLE_MESSAGE, **_FAILURE_MESSAGES}, fallback)


METHODS = [SInverseQP]
