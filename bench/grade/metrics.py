"""Physics metrics of a method's answers (DESIGN section 5); the method never grades itself.

``evaluate(pset, solutions, reference=None, method=None)`` returns one row per instance with every column
of ``METRIC_COLUMNS``, computed with array operations over the whole set (no Python loop per instance).
Force and torque parts are always reported apart (never N and N·m in one norm). Instances written in
another length unit (``extra["length_unit"]``, the ``units`` set) are graded in SI: the instance and the
answer are mapped back first (``problems.sets.units.in_si``, ``to_si``), so every column is in N and N·m.

Internal loading is measured under three definitions, each named in its columns (DESIGN section 5):

- ``vs_force``, ``vs_torque``: norms of the force and torque parts of the virtual-stick wrench
  ``h = (L2 f2 - L1 f1) / 2``, both arms' wrenches taken to the CoM (Uchiyama and Dauchez's virtual stick with
  its tips at the CoM). ``h`` is the paper's ``eps = M f`` for ``c1 = 1/2`` (eq. 20 with ``M = [-L1/2, L2/2]``),
  so the S-inverse at ``c1 = 1/2`` has ``h = 0`` by construction, and any unequal share shows in it:
  ``|h_F| = |c1 - 1/2| |Y_F|`` for the S-inverse at ``c1``.
- ``ns_force``, ``ns_torque``: the non-squeezing internal part of Walker, Freeman and Marcus (IJRR 1991) in the
  form of Erhart and Hirche (IEEE T-RO 31(5), 2015): ``f = f_m + f_i`` with the motion-inducing part
  ``f_m = M* L^T (L M* L^T)^-1 L f`` (the non-squeezing generalized inverse of the grasp matrix, weighted by
  ``M*``) and ``M* = blockdiag(m1* I3, J1*, m2* I3, J2*)``, virtual masses and inertias at the grasp points:
  block-diagonal per arm, no coupling of force and moment inside a block. A block-diagonal M* describes
  end effectors that would move as one rigid body under ``f_m`` if they were not joined by the object, so
  ``f_m`` cannot squeeze; ``f_i = f - f_m`` (``L f_i = 0``) is the rest. Here ``mi* = delta_i m`` and
  ``Ji* = delta_i K`` (K about the CoM, world axes), ``delta_1 = extra["virtual_mass_share"]`` of the instance
  (``problems.instance.VIRTUAL_MASS_SHARE``; 1/2 if absent), ``delta_2 = 1 - delta_1``: the object's own mass
  and inertia shared out as the task asks. This M* is unit-consistent (the cost it minimises,
  ``sum |F_i|^2 / mi* + n_i^T Ji*^-1 n_i``, is in N^2/kg throughout). Each column is the larger of the two
  arms' norms.
- ``vl_tension``, ``vl_shear``, ``vl_torsion``, ``vl_bending``: the same ``f_i`` as the load carried by the
  virtual link between the two grasp points (Williams and Khatib, ICRA 1993): arm 2's internal wrench moved to
  the midpoint of the grasp line (arm 1's is its opposite there, as ``L f_i = 0``), ``l = (l_F, l_n)``, split
  along and across ``u = (p2 - p1) / |p2 - p1|``: tension ``l_F . u`` (signed, > 0 pulls the grasps apart),
  shear ``|l_F - (l_F . u) u|``, torsion ``|l_n . u|``, bending ``|l_n - (l_n . u) u|``; NaN where the grasps
  coincide. ``virtual_link_basis`` and ``virtual_link_loads`` give the decomposition and its inverse.

``internal_part(pset, f)`` and ``internal_loading(pset, f)`` expose the same computations to the rest of the
suite.

How close an answer runs to its limits, and what its joint torques cost:

- ``utilisation``: the *peak utilisation* of the limits, ``max_k g_k(f) / limit_k`` over every finite limit,
  each force or wrist-torque component against the bound on the side it approaches (``f_j / upper_j`` for
  ``upper_j > 0``, ``f_j / lower_j`` for ``lower_j < 0``) and each joint torque as ``|tau_ij| / tau_max_ij``;
  at least 0, and <= 1 exactly when the answer is within every limit whose box contains 0. Scaling every
  limit by lambda divides it by lambda. A bound that excludes 0 (``upper_j <= 0`` or ``lower_j >= 0``) has
  no such ratio: an answer that breaks it beyond the tolerance of ``within_limits`` has utilisation ``inf``,
  one that meets it is not measured by it. NaN where the instance has no finite limit. This is the
  criterion the ``min-max`` method minimises (computed here on its own); the field's other measures of
  closeness (distance from mid-range, sums of squared ratios, margins in newtons) are not this column.
- ``tau_effort``: ``sum_ij (tau_ij / tau_max_ij)^2``, the joint-torque effort measured against capacity (the
  criterion of ``min-torque``, after Zheng and Luh 1989); an unlimited joint adds 0; NaN without arms.

Columns beyond the design table:

- ``lie``: the status claims something the facts contradict: ``solved`` but the answer misses ``L f = Y``
  (residual > 1e-6) or breaks a limit the method claims to honour, or ``infeasible`` on an instance that is
  known to be feasible (the reference found an optimum, or the instance has no limits at all).
  ``failed``, ``error`` and ``timeout`` are neither honest nor lies.

The contact columns (``viol_contact`` .. ``normal_excess``; ``within_limits`` and ``honest`` include the
contact conditions) are defined in ``ldbench.bench.grade.contact_metrics``.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pandas as pd

from ldbench import problems
from ldbench.methods.base import BatchSolution, Solution
from ldbench.problems.sets import units as units_set

from . import contact_metrics, grade_kernels, set_parts
from .internal_loading import (EQUAL_SHARE, INTERNAL_COLUMNS, SQUEEZE_MIN_DISTANCE, _internal_columns,  # noqa: F401
                               instance_parts as internal_loading_parts, internal_loading, internal_part,
                               motion_part, virtual_link_basis, virtual_link_frame,
                               virtual_link_loads, virtual_mass_share, virtual_masses)

FORCE = np.array([0, 1, 2, 6, 7, 8])
TORQUE = np.array([3, 4, 5, 9, 10, 11])

RESIDUAL_TOL = 1e-6   # honest "solved": relative residual of L f = Y at most this
LIMIT_ABS_TOL = 1e-6  # within_limits: excess <= LIMIT_ABS_TOL + LIMIT_REL_TOL * |bound|
LIMIT_REL_TOL = 1e-6
SHARE_MIN_FORCE = 1e-9  # share1 is NaN when |Y_F| (N) is below this
REF_GAP_FLOOR = 1e-12

METRIC_COLUMNS: dict[str, str] = {
    "res_force": "float64", "res_torque": "float64", "residual": "float64",
    "viol_force": "float64", "viol_torque": "float64", "viol_joint": "float64", "tau_ratio": "float64",
    "within_limits": "bool", "utilisation": "float64", "tau_effort": "float64",
    "vs_force": "float64", "vs_torque": "float64", "ns_force": "float64", "ns_torque": "float64",
    "vl_tension": "float64", "vl_shear": "float64", "vl_torsion": "float64", "vl_bending": "float64",
    "squeeze": "float64", "share1": "float64",
    "cost": "float64", "ref_gap": "float64", "ref_dist_force": "float64", "ref_dist_torque": "float64",
    "honest": "bool", "lie": "bool",
    **contact_metrics.COLUMNS,
}


@dataclass(frozen=True)
class ReferenceArrays:
    """The parts of a reference optimum the metrics use: ``verdict`` (n,) str in {"optimal", "infeasible",
    "flagged"}, ``f`` (n, 12) (NaN unless optimal) and ``cost`` (n,) (NaN unless optimal), all of the exact
    model. On contact instances also the reference of the inscribed pyramid with ``pyramid_facets`` sides
    (``pyramid_verdict``, ``pyramid_f``, ``pyramid_cost``; equal to the exact ones on rigid grasps) and
    ``grip_min`` (n,), the least total normal force (NaN unless known)."""

    verdict: np.ndarray
    f: np.ndarray
    cost: np.ndarray
    pyramid_verdict: np.ndarray | None = None
    pyramid_f: np.ndarray | None = None
    pyramid_cost: np.ndarray | None = None
    grip_min: np.ndarray | None = None
    pyramid_facets: int = 0

    @classmethod
    def of(cls, reference: Any, index=None) -> "ReferenceArrays":
        """The arrays of a reference with ``verdict``, ``f``, ``cost`` (optional: pyramid, grip), at ``index``."""
        out = cls(np.asarray(reference.verdict).astype(str), np.asarray(reference.f, dtype=float),
                  np.asarray(reference.cost, dtype=float),
                  *(None if getattr(reference, k, None) is None else np.asarray(getattr(reference, k))
                    for k in ("pyramid_verdict", "pyramid_f", "pyramid_cost", "grip_min")),
                  int(getattr(reference, "pyramid_facets", 0) or 0))
        return out if index is None else out.take(index)

    def take(self, index) -> "ReferenceArrays":
        """The arrays at ``index`` (positions or a mask)."""
        index = np.asarray(index)
        pick = lambda a: None if a is None else a[index]
        return ReferenceArrays(self.verdict[index], self.f[index], self.cost[index], pick(self.pyramid_verdict),
                               pick(self.pyramid_f), pick(self.pyramid_cost), pick(self.grip_min),
                               self.pyramid_facets)

    def for_method(self, method: Any) -> "ReferenceArrays":
        """The reference a method is graded on (``contact_metrics.graded_reference``)."""
        return contact_metrics.graded_reference(self, method)


def _as_batch(solutions: BatchSolution | Sequence[Solution]) -> BatchSolution:
    if isinstance(solutions, BatchSolution):
        return solutions
    return BatchSolution.from_solutions(list(solutions))


def _row_max(a: np.ndarray, signed_zeros: bool = True, columns=None) -> np.ndarray:
    """``a[:, columns].max(axis=1)`` of a 2-d float array (all columns by default), bit for bit, as a running
    maximum over the columns (a reduction along a short axis costs ten times more). The maximum of a row is
    unique but for the sign of a zero: where a row's maximum is zero and ``a`` may hold -0.0
    (``signed_zeros``), numpy's own reduction decides."""
    out = None
    for j in range(a.shape[1]) if columns is None else columns:
        out = a[:, j] if out is None else np.maximum(out, a[:, j])
    if signed_zeros and (out == 0.0).any():  # the layout of the reduced array matters: a[:, columns] as numpy makes it
        return a.max(axis=1) if columns is None else a[:, columns].max(axis=1)
    return out


def _row_all(a: np.ndarray, columns=None) -> np.ndarray:
    """``a[:, columns].all(axis=1)`` of a 2-d bool array (all columns by default), column by column."""
    out = None
    for j in range(a.shape[1]) if columns is None else columns:
        out = a[:, j] if out is None else out & a[:, j]
    return out


def _row_any(a: np.ndarray) -> np.ndarray:
    """``a.any(axis=1)`` of a 2-d bool array, column by column."""
    out = a[:, 0]
    for j in range(1, a.shape[1]):
        out = out | a[:, j]
    return out


def _inf_norm(a: np.ndarray) -> np.ndarray:
    return _row_max(np.abs(a), signed_zeros=False)  # |a| holds no -0.0


def _box_bounds(lower: np.ndarray, upper: np.ndarray) -> tuple:
    """The tolerances of the bounds and whether any bound is a zero (instance-only)."""
    return (LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(lower), LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(upper),
            np.array(bool((lower == 0.0).any() or (upper == 0.0).any())))


def _box(f: np.ndarray, lower: np.ndarray, upper: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest excess of f over its bounds on components ``idx`` (>= 0, NaN if f is NaN) and whether every
    excess is within tolerance."""
    with np.errstate(invalid="ignore"):
        below = lower[:, idx] - f[:, idx]
        above = f[:, idx] - upper[:, idx]
        excess = np.maximum(np.maximum(below, above), 0.0)
        ok = (below <= LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(lower[:, idx])) & (
            above <= LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(upper[:, idx]))
    return _row_max(excess), _row_all(ok)


def _boxes(f: np.ndarray, lower: np.ndarray, upper: np.ndarray, bounds: tuple) -> tuple[np.ndarray, ...]:
    """``_box`` on the force and on the torque components: viol_force, force_ok, viol_torque, torque_ok.

    Without a zero bound, both at once over all 12 components (the same numbers: a difference is -0.0 only as
    (-0.0) - (+0.0), so no maximum below meets a tie of +0.0 and -0.0 that the layout of its operands could
    settle otherwise); with one, component group by component group as ``_box`` takes them."""
    tol_lo, tol_up, zero_bound = bounds
    if zero_bound:
        return (*_box(f, lower, upper, FORCE), *_box(f, lower, upper, TORQUE))
    with np.errstate(invalid="ignore"):
        below = lower - f
        above = f - upper
        excess = np.maximum(np.maximum(below, above), 0.0)
        ok = (below <= tol_lo) & (above <= tol_up)
    return (_row_max(excess, False, FORCE), _row_all(ok, FORCE), _row_max(excess, False, TORQUE),
            _row_all(ok, TORQUE))


def _share_parts(Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``|Y_F|^2`` and where ``|Y_F|`` is large enough for ``share1`` (instance-only)."""
    yf2 = np.einsum("ni,ni->n", Y[:, :3], Y[:, :3])
    return yf2, np.sqrt(yf2) > SHARE_MIN_FORCE


def _has_limits(pset: problems.ProblemSet, limited_joints: np.ndarray) -> np.ndarray:
    """(n,) bool: the instance has a finite force or torque bound, a joint-torque limit or contacts."""
    has = _row_any(np.isfinite(pset.lower)) | _row_any(np.isfinite(pset.upper)) | limited_joints
    return has | pset.contact_arrays["present"] if pset.has_contacts else has


def _joint_metrics(pset: problems.ProblemSet, f: np.ndarray) -> tuple[np.ndarray, ...]:
    """viol_joint, tau_ratio, tau_effort (NaN without arms) and the joint part of within_limits (True without
    arms), with tau_i = bias_i + J_i^T f_i (eq. 1)."""
    n = len(pset)
    viol = np.full(n, np.nan)
    ratio = np.full(n, np.nan)
    effort = np.full(n, np.nan)
    ok = np.ones(n, dtype=bool)
    for idx, dofs in _arm_groups(pset):
        if dofs is None:
            continue
        sub = pset if len(idx) == n else pset[idx]
        excess_parts, ratio_parts, ok_parts = [], [], []
        effort[idx] = 0.0
        for arm, part in ((1, slice(0, 6)), (2, slice(6, 12))):
            J = sub.arm_array(f"J{arm}")
            tau = sub.arm_array(f"bias{arm}") + np.einsum("nji,nj->ni", J, f[idx, part])
            tau_max = sub.arm_array(f"tau_max{arm}")
            with np.errstate(invalid="ignore"):
                excess = np.abs(tau) - tau_max
                excess_parts.append(np.maximum(excess, 0.0).max(axis=1))
                ratio_parts.append((np.abs(tau) / tau_max).max(axis=1))
                ok_parts.append((excess <= LIMIT_ABS_TOL + LIMIT_REL_TOL * tau_max).all(axis=1))
                effort[idx] += ((tau / tau_max) ** 2).sum(axis=1)  # an unlimited joint (tau_max = inf) adds 0
        viol[idx] = np.maximum(*excess_parts)
        ratio[idx] = np.maximum(*ratio_parts)
        ok[idx] = ok_parts[0] & ok_parts[1]
    return viol, ratio, effort, ok


def _box_utilisation(f: np.ndarray, lower: np.ndarray, upper: np.ndarray, parts: tuple | None = None,
                     finite: np.ndarray | None = None) -> np.ndarray:
    """(n,) the largest ratio of a component of f to the bound on the side it approaches (``f_j / upper_j``
    for ``upper_j > 0``, ``f_j / lower_j`` for ``lower_j < 0``), at least 0; ``inf`` where f breaks a bound that
    excludes 0 (``upper_j <= 0`` or ``lower_j >= 0``, beyond the tolerance of ``within_limits``); NaN where the
    instance has no finite bound or f is NaN."""
    parts = _utilisation_parts(lower, upper) if parts is None else parts
    up_side, lo_side, zero_up, zero_lo, bounded = parts
    with np.errstate(invalid="ignore", divide="ignore"):
        up = np.where(up_side, f / upper, -np.inf)
        lo = np.where(lo_side, f / lower, -np.inf)
        broken = None  # bounds that exclude 0 are rare: their masks are kept only where they occur
        if zero_up is not None:
            broken = zero_up & (f - upper > LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(upper))
        if zero_lo is not None:
            broken_lo = zero_lo & (lower - f > LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(lower))
            broken = broken_lo if broken is None else broken | broken_lo
    util = np.maximum(_row_max(np.maximum(up, lo)), 0.0)
    if broken is not None:
        util = np.where(_row_any(broken), np.inf, util)
    finite = _row_all(np.isfinite(f)) if finite is None else finite
    return np.where(bounded & finite, util, np.nan)


def _utilisation_parts(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, ...]:
    """The masks of ``_box_utilisation`` (instance-only): the sides a ratio is taken on, the finite bounds
    that exclude 0 (None where there is none), and whether an instance has a finite bound."""
    zero_up, zero_lo = np.isfinite(upper) & (upper <= 0), np.isfinite(lower) & (lower >= 0)
    return (np.isfinite(upper) & (upper > 0), np.isfinite(lower) & (lower < 0),
            zero_up if zero_up.any() else None, zero_lo if zero_lo.any() else None,
            (np.isfinite(lower) | np.isfinite(upper)).any(axis=1))


# --- what grading needs of a set's instances alone, computed on first use and kept (set_parts) ----------------

def _length_unit(pset: problems.ProblemSet):
    return set_parts.part(pset, "length_units", lambda: units_set.length_units(pset))


def _in_si(pset: problems.ProblemSet) -> problems.ProblemSet:
    return set_parts.part(pset, "si", lambda: units_set.in_si(pset))


def _residual_floor(pset: problems.ProblemSet) -> tuple[np.ndarray, np.ndarray]:
    Y = pset.Y
    return set_parts.part(pset, "residual_floor", lambda: (
        np.maximum(1.0, _inf_norm(Y[:, :3])), np.maximum(1.0, _inf_norm(Y[:, 3:]))))


def _bounds(pset: problems.ProblemSet) -> tuple:
    lower, upper = pset.lower, pset.upper
    return set_parts.part(pset, "box", lambda: (_box_bounds(lower, upper), _utilisation_parts(lower, upper)))


def _limited_joints(pset: problems.ProblemSet) -> np.ndarray:
    return set_parts.part(pset, "limited_joints", lambda: set_parts.limited_joints(pset))


def _share(pset: problems.ProblemSet) -> tuple[np.ndarray, np.ndarray]:
    return set_parts.part(pset, "share", lambda: _share_parts(pset.Y))


def _has_limits_of(pset: problems.ProblemSet) -> np.ndarray:
    return set_parts.part(pset, "has_limits", lambda: _has_limits(pset, _limited_joints(pset)))


def _arm_groups(pset: problems.ProblemSet) -> tuple:
    return set_parts.part(pset, "arm_groups", lambda: set_parts.arm_groups(pset))


def instance_parts(pset: problems.ProblemSet) -> None:
    """Compute now, and keep for the set's methods, everything ``evaluate_arrays`` needs of the instances of
    ``pset`` alone (its ``L1, L2, Y``, the bounds' masks and tolerances, the internal-loading geometry, ...),
    which it would otherwise compute for the first method it grades on the set: the same arrays."""
    if not len(pset):
        return
    if _length_unit(pset) is not None:
        pset = _in_si(pset)
    pset.L1, pset.L2, pset.Y  # noqa: B018 - the derived quantities, computed once
    _residual_floor(pset), _bounds(pset), _share(pset), _has_limits_of(pset), _arm_groups(pset)
    internal_loading_parts(pset, factors=kernels_ready())


def evaluate(pset: problems.ProblemSet, solutions: BatchSolution | Sequence[Solution], reference: Any = None,
             method: Any = None) -> pd.DataFrame:
    """Every metric column of DESIGN section 5 for the answers ``solutions`` to the instances of ``pset``.

    ``reference`` is any object with per-instance ``verdict``, ``f`` and ``cost`` (a ``bench.reference``
    Reference, or ``ReferenceArrays``) aligned with ``pset``; without it the ``ref_*`` columns are NaN.
    ``method`` supplies ``capabilities``: a method that claims ``force_limits`` / ``torque_limits`` is only
    honest when its answer is within those limits. The timing columns come from ``bench.timing``.
    """
    return pd.DataFrame(evaluate_arrays(pset, solutions, reference, method), columns=list(METRIC_COLUMNS))


def evaluate_arrays(pset: problems.ProblemSet, solutions: BatchSolution | Sequence[Solution], reference: Any = None,
                    method: Any = None, compiled: bool | None = None) -> dict[str, np.ndarray]:
    """``evaluate`` as a dict of numpy arrays (column -> (n,) array of the column's dtype). ``compiled``: the
    per-row passes in ``grade_kernels`` (the same bits; default: where they passed their self-test) or numpy's."""
    batch = _as_batch(solutions)
    n = len(pset)
    if len(batch) != n:
        raise ValueError(f"solutions: {len(batch)} answers for a set of {n} instances; the rule is one per instance")
    f = batch.f
    if f.shape != (n, 12):
        raise ValueError(f"solutions: f has shape {f.shape}; the rule is ({n}, 12)")
    status = np.asarray(batch.status)
    if status.dtype != object:  # a BatchSolution holds str objects, compared as they are
        status = status.astype(str)
    out: dict[str, np.ndarray] = {}
    if n == 0:
        return {c: np.zeros(0, dtype=t) for c, t in METRIC_COLUMNS.items()}

    # Instances written in another length unit (the `units` set) are graded in SI, so that every column is
    # in N and N·m and the residual's floor max(1, |Y|) means 1 N / 1 N·m on every instance.
    length_unit = _length_unit(pset)
    if length_unit is not None:
        pset, f = _in_si(pset), units_set.to_si(f, length_unit)
        if reference is not None:
            ref = reference if isinstance(reference, ReferenceArrays) else ReferenceArrays.of(reference)
            reference = dataclasses.replace(ref, f=units_set.to_si(ref.f, length_unit),
                                            pyramid_f=None if ref.pyramid_f is None else units_set.to_si(ref.pyramid_f, length_unit))

    L1, L2, Y = pset.L1, pset.L2, pset.Y
    floor_force, floor_torque = _residual_floor(pset)
    if compiled is None:
        compiled = kernels_ready()
    compiled = compiled and grade_kernels.fits(L1, L2, Y, f, pset.weights)
    if compiled:
        w1, w2, out["res_force"], out["res_torque"] = grade_kernels.wrench_rows(L1, L2, Y, f)
    else:
        w1 = np.einsum("nij,nj->ni", L1, f[:, :6])  # L1 f1: arm 1's wrench at the CoM
        w2 = np.einsum("nij,nj->ni", L2, f[:, 6:])
        r = w1 + w2 - Y                                # L f - Y (eq. 6)
        out["res_force"] = _inf_norm(r[:, :3])
        out["res_torque"] = _inf_norm(r[:, 3:])
    out["residual"] = np.maximum(out["res_force"] / floor_force, out["res_torque"] / floor_torque)

    lower, upper = pset.lower, pset.upper
    bounds = _bounds(pset)
    out["viol_force"], box_force_ok, out["viol_torque"], box_torque_ok = _boxes(f, lower, upper, bounds[0])
    out["viol_joint"], out["tau_ratio"], out["tau_effort"], joint_ok = _joint_metrics(pset, f)
    limited_joints = _limited_joints(pset)
    finite = _row_all(np.isfinite(f))
    out["utilisation"] = np.fmax(_box_utilisation(f, lower, upper, bounds[1], finite),
                                 np.where(limited_joints, out["tau_ratio"], np.nan))
    box_ok = box_force_ok & box_torque_ok
    contact = contact_metrics.contact_conditions(pset, f, LIMIT_ABS_TOL, LIMIT_REL_TOL)
    contact_ok = contact.pop("ok")
    out.update(contact)
    out["within_limits"] = box_ok & joint_ok & contact_ok & finite

    out.update(_internal_columns(pset, f, w1, w2, compiled))
    yf2, shared = _share(pset)
    if compiled:
        out["cost"], out["share1"] = grade_kernels.cost_share(pset.weights, f, w1, Y, yf2, shared)
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            share = np.einsum("ni,ni->n", w1[:, :3], Y[:, :3]) / yf2
        out["share1"] = np.where(shared, share, np.nan)
        out["cost"] = 0.5 * np.einsum("ni,ni->n", pset.weights, f * f)

    has_limits = _has_limits_of(pset)
    out["grip_ratio"] = out["normal_excess"] = np.full(n, np.nan)
    if reference is not None:
        exact = reference if isinstance(reference, ReferenceArrays) else ReferenceArrays.of(reference)
        if len(exact.verdict) != n:
            raise ValueError(f"reference: {len(exact.verdict)} instances for a set of {n}; the rule is one per instance")
        out.update(contact_metrics.reference_columns(pset, out["normal_force"], exact))
        ref = exact.for_method(method)
        optimal = ref.verdict == "optimal"
        with np.errstate(invalid="ignore"):
            gap = (out["cost"] - ref.cost) / np.maximum(ref.cost, REF_GAP_FLOOR)
            diff = f - ref.f
        out["ref_gap"] = np.where(optimal, gap, np.nan)
        diff = np.abs(diff)
        out["ref_dist_force"] = np.where(optimal, _row_max(diff, False, FORCE), np.nan)
        out["ref_dist_torque"] = np.where(optimal, _row_max(diff, False, TORQUE), np.nan)
        proven_infeasible = ref.verdict == "infeasible"
        known_feasible = optimal | ~has_limits
    else:
        out["ref_gap"] = out["ref_dist_force"] = out["ref_dist_torque"] = np.full(n, np.nan)
        proven_infeasible = np.zeros(n, dtype=bool)
        known_feasible = ~has_limits

    capabilities = frozenset(getattr(method, "capabilities", ()) or ())
    with np.errstate(invalid="ignore"):
        accurate = out["residual"] <= RESIDUAL_TOL
    claimed_ok = accurate & finite
    if "force_limits" in capabilities:
        claimed_ok &= box_ok
    if "torque_limits" in capabilities:
        claimed_ok &= joint_ok
    if "contacts" in capabilities:
        claimed_ok &= contact_ok
    solved = status == "solved"
    infeasible = status == "infeasible"
    out["honest"] = (solved & claimed_ok) | (infeasible & proven_infeasible)
    out["lie"] = (solved & ~claimed_ok) | (infeasible & known_feasible)
    return {c: np.asarray(out[c], dtype=t) for c, t in METRIC_COLUMNS.items()}


def kernels_self_test() -> str:
    """'' when the compiled passes of ``grade_kernels`` grade its test piece as numpy's passes do, bit for bit
    (``grade_kernels.self_test``), else what differs."""
    return grade_kernels.self_test(evaluate_arrays)


@functools.lru_cache(maxsize=1)
def kernels_reason() -> str:
    """'' when grading runs the compiled passes (numba compiles or loads them and ``kernels_self_test``
    passes), else why numpy's passes serve (the same columns, slower; the run says so once). Never raises."""
    try:
        return kernels_self_test()
    except Exception as exc:  # noqa: BLE001 - numba missing, or it cannot compile: numpy's passes serve
        return f"{type(exc).__name__}: {exc}"


def kernels_ready() -> bool:
    return kernels_reason() == ""
