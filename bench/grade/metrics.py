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
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pandas as pd

from ldbench import problems
from ldbench.methods.base import BatchSolution, Solution
from ldbench.problems.sets import units as units_set

from . import contact_metrics

FORCE = np.array([0, 1, 2, 6, 7, 8])
TORQUE = np.array([3, 4, 5, 9, 10, 11])

RESIDUAL_TOL = 1e-6   # honest "solved": relative residual of L f = Y at most this
LIMIT_ABS_TOL = 1e-6  # within_limits: excess <= LIMIT_ABS_TOL + LIMIT_REL_TOL * |bound|
LIMIT_REL_TOL = 1e-6
SHARE_MIN_FORCE = 1e-9  # share1 is NaN when |Y_F| (N) is below this
SQUEEZE_MIN_DISTANCE = 1e-12  # squeeze is NaN when the grasps are closer than this (m)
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


def _inf_norm(a: np.ndarray) -> np.ndarray:
    return np.abs(a).max(axis=-1)


def _box(f: np.ndarray, lower: np.ndarray, upper: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Largest excess of f over its bounds on components ``idx`` (>= 0, NaN if f is NaN) and whether every
    excess is within tolerance."""
    with np.errstate(invalid="ignore"):
        below = lower[:, idx] - f[:, idx]
        above = f[:, idx] - upper[:, idx]
        excess = np.maximum(np.maximum(below, above), 0.0)
        ok = (below <= LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(lower[:, idx])) & (
            above <= LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(upper[:, idx]))
    return excess.max(axis=1), ok.all(axis=1)


def _joint_groups(pset: problems.ProblemSet) -> list[tuple[np.ndarray, tuple[int, int] | None]]:
    """Instances grouped by the shape of their arms (None: no arms); one group in every built-in set."""
    dofs = [None if p.arms is None else p.arms.dofs for p in pset]
    groups: dict[Any, list[int]] = {}
    for i, d in enumerate(dofs):
        groups.setdefault(d, []).append(i)
    return [(np.asarray(idx), d) for d, idx in groups.items()]


def _joint_metrics(pset: problems.ProblemSet, f: np.ndarray) -> tuple[np.ndarray, ...]:
    """viol_joint, tau_ratio, tau_effort (NaN without arms) and the joint part of within_limits (True without
    arms), with tau_i = bias_i + J_i^T f_i (eq. 1)."""
    n = len(pset)
    viol = np.full(n, np.nan)
    ratio = np.full(n, np.nan)
    effort = np.full(n, np.nan)
    ok = np.ones(n, dtype=bool)
    for idx, dofs in _joint_groups(pset):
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


def _box_utilisation(f: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(n,) the largest ratio of a component of f to the bound on the side it approaches (``f_j / upper_j``
    for ``upper_j > 0``, ``f_j / lower_j`` for ``lower_j < 0``), at least 0; ``inf`` where f breaks a bound that
    excludes 0 (``upper_j <= 0`` or ``lower_j >= 0``, beyond the tolerance of ``within_limits``); NaN where the
    instance has no finite bound or f is NaN."""
    with np.errstate(invalid="ignore", divide="ignore"):
        up = np.where(np.isfinite(upper) & (upper > 0), f / upper, -np.inf)
        lo = np.where(np.isfinite(lower) & (lower < 0), f / lower, -np.inf)
        broken_up = np.isfinite(upper) & (upper <= 0) & (f - upper > LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(upper))
        broken_lo = np.isfinite(lower) & (lower >= 0) & (lower - f > LIMIT_ABS_TOL + LIMIT_REL_TOL * np.abs(lower))
    util = np.maximum(np.maximum(up, lo).max(axis=1), 0.0)
    util = np.where((broken_up | broken_lo).any(axis=1), np.inf, util)
    bounded = (np.isfinite(lower) | np.isfinite(upper)).any(axis=1)
    return np.where(bounded & np.isfinite(f).all(axis=1), util, np.nan)


# --- internal loading -----------------------------------------------------------------------------------

INTERNAL_COLUMNS = ("vs_force", "vs_torque", "ns_force", "ns_torque", "vl_tension", "vl_shear", "vl_torsion",
                    "vl_bending", "squeeze")
EQUAL_SHARE = 0.5


def virtual_mass_share(pset: problems.ProblemSet) -> np.ndarray:
    """(n,) arm 1's virtual-mass share delta_1 of each instance: ``extra["virtual_mass_share"]`` where the
    instance has one (checked at construction: 0 <= delta_1 <= 1), else 1/2."""
    key = problems.instance.VIRTUAL_MASS_SHARE
    return np.array([float(p.extra[key].reshape(-1)[0]) if key in p.extra else EQUAL_SHARE for p in pset])


def virtual_masses(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 12, 12) ``M* = blockdiag(d1 m I3, d1 K, d2 m I3, d2 K)`` of each instance (module docstring):
    Erhart and Hirche's weighting of the non-squeezing generalized inverse, the object's mass m and inertia K
    about the CoM shared between virtual masses and inertias at the grasp points, d1 = ``virtual_mass_share``,
    d2 = 1 - d1. Positive semi-definite; ``L M* L^T`` is positive definite for every d1 in [0, 1]."""
    d1 = virtual_mass_share(pset)
    n = len(pset)
    M = np.zeros((n, 12, 12))
    eye = np.eye(3)
    for d, sl in ((d1, slice(0, 6)), (1.0 - d1, slice(6, 12))):
        block = np.zeros((n, 6, 6))
        block[:, :3, :3] = (d * pset.mass)[:, None, None] * eye
        block[:, 3:, 3:] = d[:, None, None] * pset.inertia
        M[:, sl, sl] = block
    return M


def _skew(v: np.ndarray) -> np.ndarray:
    """(n, 3, 3) skew(v) for v (n, 3): skew(v) @ b == cross(v, b)."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return S - np.swapaxes(S, -1, -2)


def _midpoint_grasp_matrix(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 6, 12) ``G = T L``: each arm's wrench taken to the midpoint of the grasp line and written in the
    ``virtual_link_frame`` (world axes where the grasps coincide), ``G_1 = [[R, 0], [R skew(-d/2), R]]``,
    ``G_2 = [[R, 0], [R skew(d/2), R]]``, d = p2 - p1. T is invertible, so ``G f = T L f``."""
    R = virtual_link_frame(pset)
    R = np.where(np.isfinite(R), R, np.eye(3))
    S = _skew((pset.r1 - pset.r2) / 2.0)
    G = np.zeros((len(pset), 6, 12))
    for sl, sign in ((slice(0, 6), -1.0), (slice(6, 12), 1.0)):
        block = np.zeros((len(pset), 6, 6))
        block[:, :3, :3] = R
        block[:, 3:, :3] = sign * (R @ S)
        block[:, 3:, 3:] = R
        G[:, :, sl] = block
    return G


def motion_part(pset: problems.ProblemSet, f) -> np.ndarray:
    """(n, 12) the motion-inducing part ``f_m = M* L^T (L M* L^T)^-1 L f`` of answers f (n, 12) under each
    instance's ``virtual_masses``. It depends on f only through ``L f`` (any two answers of ``L f = Y`` have
    the same f_m). In the instance's own units: M* is built from its m and K, so the decomposition commutes
    with a change of length unit.

    Computed as ``M* G^T (G M* G^T)^-1 G f`` with ``G = T L`` (``_midpoint_grasp_matrix``; the same f_m for
    any invertible T) and the 6 x 6 system equilibrated by its diagonal: at the midpoint and in the
    grasp-line frame the ill-conditioning of long lever arms (``|d|^2 m`` across the line against K along it) is
    a scaling of the axes, which the equilibration removes; in world axes at the CoM the same solve loses
    1e-7 N·m on ``lever-arm`` at ``|r| = 100 m``."""
    f = np.asarray(f, dtype=float)
    if f.shape != (len(pset), 12):
        raise ValueError(f"f: shape {f.shape}; the rule is ({len(pset)}, 12), one answer per instance")
    if not len(pset):
        return np.zeros((0, 12))
    G = _midpoint_grasp_matrix(pset)
    GM = G @ virtual_masses(pset)                                   # (n, 6, 12)
    A = GM @ np.swapaxes(G, 1, 2)                                   # G M* G^T, (n, 6, 6)
    scale = 1.0 / np.sqrt(np.einsum("nii->ni", A))                  # positive: G M* G^T is positive definite
    As = A * scale[:, :, None] * scale[:, None, :]
    b = np.einsum("nij,nj->ni", G, f) * scale
    lam = np.linalg.solve(As, b[..., None])[..., 0] * scale
    return np.einsum("nji,nj->ni", GM, lam)


def internal_part(pset: problems.ProblemSet, f) -> np.ndarray:
    """(n, 12) the non-squeezing internal part ``f_i = f - f_m`` of answers f (n, 12) (Erhart and Hirche 2015;
    module docstring), ``L f_i = 0``; under each instance's ``virtual_masses`` and in its own units."""
    f = np.asarray(f, dtype=float)
    return f - motion_part(pset, f)


def virtual_link_frame(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 3, 3) the link frame, rows ``u, e1, e2`` (world axes, right-handed): ``u = (p2 - p1) / |p2 - p1|``
    along the grasp line, ``e1`` the unit part of the world axis least aligned with u that is normal to u,
    ``e2 = u x e1``. NaN where the grasps are closer than ``SQUEEZE_MIN_DISTANCE``."""
    d = pset.r1 - pset.r2                                           # p2 - p1
    dist = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[:, None]
    u[dist <= SQUEEZE_MIN_DISTANCE] = np.nan
    axis = np.eye(3)[np.argmin(np.abs(np.nan_to_num(u)), axis=1)]
    with np.errstate(invalid="ignore"):
        e1 = axis - np.einsum("ni,ni->n", axis, u)[:, None] * u
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return np.stack([u, e1, np.cross(u, e1)], axis=1)


def virtual_link_basis(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 12, 6) B with ``f_i = B c``: the internal wrench whose virtual-link load (Williams and Khatib 1993)
    has the coordinates ``c = (tension, shear_e1, shear_e2, torsion, bending_e1, bending_e2)`` in the
    ``virtual_link_frame`` (N and N·m). The link load ``l = (l_F, l_n)`` is arm 2's wrench moved to the
    midpoint of the grasp line; with ``d = p2 - p1``: ``F2 = l_F``, ``n2 = l_n - (d / 2) x l_F``,
    ``F1 = -l_F``, ``n1 = -l_n - (d / 2) x l_F``, so ``L B = 0`` and B maps R^6 onto the null space of L."""
    frame = virtual_link_frame(pset)                               # rows u, e1, e2
    axes = np.swapaxes(frame, 1, 2)                                # columns: world vector = axes @ coords
    S = _skew((pset.r1 - pset.r2) / 2.0)                            # skew(d / 2)
    B = np.zeros((len(pset), 12, 6))
    B[:, 0:3, 0:3] = -axes
    B[:, 3:6, 0:3] = -S @ axes
    B[:, 3:6, 3:6] = -axes
    B[:, 6:9, 0:3] = axes
    B[:, 9:12, 0:3] = -S @ axes
    B[:, 9:12, 3:6] = axes
    return B


def virtual_link_loads(pset: problems.ProblemSet, f_internal) -> np.ndarray:
    """(n, 6) the coordinates ``c`` of ``virtual_link_basis`` of internal wrenches f_internal (n, 12):
    ``l = ((F2 - F1) / 2, (n2 + (d/2) x F2 - n1 + (d/2) x F1) / 2)`` (both arms' wrenches moved to the midpoint;
    equal halves when ``L f_internal = 0``, so ``B c = f_internal`` exactly there) in the link frame."""
    f = np.asarray(f_internal, dtype=float)
    half = (pset.r1 - pset.r2) / 2.0
    F1, n1, F2, n2 = f[:, 0:3], f[:, 3:6], f[:, 6:9], f[:, 9:12]
    l_F = (F2 - F1) / 2.0
    l_n = (n2 + np.cross(half, F2) - n1 + np.cross(half, F1)) / 2.0
    frame = virtual_link_frame(pset)
    return np.concatenate([np.einsum("nij,nj->ni", frame, l_F), np.einsum("nij,nj->ni", frame, l_n)], axis=1)


def _internal_columns(pset: problems.ProblemSet, f: np.ndarray, w1: np.ndarray, w2: np.ndarray) -> dict:
    """The columns ``INTERNAL_COLUMNS`` for answers f in SI; w_i = L_i f_i (n, 6)."""
    out: dict[str, np.ndarray] = {}
    h = (w2 - w1) / 2.0                            # the virtual stick at the CoM, = eps for c1 = 1/2 (eq. 20)
    out["vs_force"] = np.linalg.norm(h[:, :3], axis=1)
    out["vs_torque"] = np.linalg.norm(h[:, 3:], axis=1)
    fi = internal_part(pset, f)
    out["ns_force"] = np.maximum(np.linalg.norm(fi[:, 0:3], axis=1), np.linalg.norm(fi[:, 6:9], axis=1))
    out["ns_torque"] = np.maximum(np.linalg.norm(fi[:, 3:6], axis=1), np.linalg.norm(fi[:, 9:12], axis=1))
    c = virtual_link_loads(pset, fi)
    out["vl_tension"] = c[:, 0]
    out["vl_shear"] = np.linalg.norm(c[:, 1:3], axis=1)
    out["vl_torsion"] = np.abs(c[:, 3])
    out["vl_bending"] = np.linalg.norm(c[:, 4:6], axis=1)
    d = pset.r1 - pset.r2                          # = p2 - p1: from grasp 1 to grasp 2
    dist = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[:, None]
        squeeze = np.einsum("ni,ni->n", f[:, 0:3] - f[:, 6:9], u) / 2.0
    out["squeeze"] = np.where(dist > SQUEEZE_MIN_DISTANCE, squeeze, np.nan)
    return out


def internal_loading(pset: problems.ProblemSet, f) -> dict[str, np.ndarray]:
    """The internal-loading columns of answers f (n, 12) to the instances of pset, each (n,) float in SI
    (instances in another length unit are mapped back first, as in ``evaluate``): ``vs_force``,
    ``vs_torque``, ``ns_force``, ``ns_torque``, ``vl_tension``, ``vl_shear``, ``vl_torsion``, ``vl_bending``,
    ``squeeze`` (definitions in the module docstring)."""
    f = np.asarray(f, dtype=float)
    if f.shape != (len(pset), 12):
        raise ValueError(f"f: shape {f.shape}; the rule is ({len(pset)}, 12), one answer per instance")
    if not len(pset):
        return {c: np.zeros(0) for c in INTERNAL_COLUMNS}
    length_unit = units_set.length_units(pset)
    if length_unit is not None:
        pset, f = units_set.in_si(pset), units_set.to_si(f, length_unit)
    w1 = np.einsum("nij,nj->ni", pset.L1, f[:, :6])
    w2 = np.einsum("nij,nj->ni", pset.L2, f[:, 6:])
    return {c: np.asarray(v, dtype=float) for c, v in _internal_columns(pset, f, w1, w2).items()}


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
                    method: Any = None) -> dict[str, np.ndarray]:
    """``evaluate`` as a dict of numpy arrays (column -> (n,) array of the column's dtype)."""
    batch = _as_batch(solutions)
    n = len(pset)
    if len(batch) != n:
        raise ValueError(f"solutions: {len(batch)} answers for a set of {n} instances; the rule is one per instance")
    f = batch.f
    if f.shape != (n, 12):
        raise ValueError(f"solutions: f has shape {f.shape}; the rule is ({n}, 12)")
    status = np.asarray(batch.status).astype(str)
    out: dict[str, np.ndarray] = {}
    if n == 0:
        return {c: np.zeros(0, dtype=t) for c, t in METRIC_COLUMNS.items()}

    # Instances written in another length unit (the `units` set) are graded in SI, so that every column is
    # in N and N·m and the residual's floor max(1, |Y|) means 1 N / 1 N·m on every instance.
    length_unit = units_set.length_units(pset)
    if length_unit is not None:
        pset, f = units_set.in_si(pset), units_set.to_si(f, length_unit)
        if reference is not None:
            ref = reference if isinstance(reference, ReferenceArrays) else ReferenceArrays.of(reference)
            reference = dataclasses.replace(ref, f=units_set.to_si(ref.f, length_unit),
                                            pyramid_f=None if ref.pyramid_f is None else units_set.to_si(ref.pyramid_f, length_unit))

    L1, L2, Y = pset.L1, pset.L2, pset.Y
    w1 = np.einsum("nij,nj->ni", L1, f[:, :6])  # L1 f1: arm 1's wrench at the CoM
    w2 = np.einsum("nij,nj->ni", L2, f[:, 6:])
    r = w1 + w2 - Y                                # L f - Y (eq. 6)
    out["res_force"] = _inf_norm(r[:, :3])
    out["res_torque"] = _inf_norm(r[:, 3:])
    out["residual"] = np.maximum(out["res_force"] / np.maximum(1.0, _inf_norm(Y[:, :3])),
                                 out["res_torque"] / np.maximum(1.0, _inf_norm(Y[:, 3:])))

    lower, upper = pset.lower, pset.upper
    out["viol_force"], box_force_ok = _box(f, lower, upper, FORCE)
    out["viol_torque"], box_torque_ok = _box(f, lower, upper, TORQUE)
    out["viol_joint"], out["tau_ratio"], out["tau_effort"], joint_ok = _joint_metrics(pset, f)
    limited_joints = np.array([p.has_torque_limits for p in pset]) if any(p.arms is not None for p in pset) \
        else np.zeros(n, dtype=bool)
    out["utilisation"] = np.fmax(_box_utilisation(f, lower, upper), np.where(limited_joints, out["tau_ratio"], np.nan))
    box_ok = box_force_ok & box_torque_ok
    finite = np.isfinite(f).all(axis=1)
    contact = contact_metrics.contact_conditions(pset, f, LIMIT_ABS_TOL, LIMIT_REL_TOL)
    contact_ok = contact.pop("ok")
    out.update(contact)
    out["within_limits"] = box_ok & joint_ok & contact_ok & finite

    out.update(_internal_columns(pset, f, w1, w2))
    yf2 = np.einsum("ni,ni->n", Y[:, :3], Y[:, :3])
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.einsum("ni,ni->n", w1[:, :3], Y[:, :3]) / yf2
    out["share1"] = np.where(np.sqrt(yf2) > SHARE_MIN_FORCE, share, np.nan)
    out["cost"] = 0.5 * np.einsum("ni,ni->n", pset.weights, f * f)

    has_limits = np.isfinite(lower).any(axis=1) | np.isfinite(upper).any(axis=1) | limited_joints
    if pset.has_contacts:
        has_limits |= pset.contact_arrays["present"]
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
        out["ref_dist_force"] = np.where(optimal, _inf_norm(diff[:, FORCE]), np.nan)
        out["ref_dist_torque"] = np.where(optimal, _inf_norm(diff[:, TORQUE]), np.nan)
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
