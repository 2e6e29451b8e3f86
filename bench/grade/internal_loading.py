"""The internal-loading columns of a method's answers (DESIGN section 5; definitions in the docstring of
``ldbench.bench.grade.metrics``): the virtual stick, Erhart and Hirche's non-squeezing decomposition under
virtual masses and inertias, and the virtual link of Williams and Khatib, vectorised over a set.

The parts that depend on the instances alone (the midpoint grasp matrices, ``G M*`` and the equilibrated
``G M* G^T``, the virtual-link frames, the grasp lines) are computed once per set (``set_parts``) and shared
by every method graded on it.
"""

from __future__ import annotations

import numpy as np

from ldbench import problems
from ldbench.problems.sets import units as units_set

from . import grade_kernels, set_parts

SQUEEZE_MIN_DISTANCE = 1e-12  # squeeze is NaN when the grasps are closer than this (m)
BLOCK = 256  # instances per block where a (n, 12, 12) array would be made whole

INTERNAL_COLUMNS = ("vs_force", "vs_torque", "ns_force", "ns_torque", "vl_tension", "vl_shear", "vl_torsion",
                    "vl_bending", "squeeze")
EQUAL_SHARE = 0.5


def virtual_mass_share(pset: problems.ProblemSet) -> np.ndarray:
    """(n,) arm 1's virtual-mass share delta_1 of each instance: ``extra["virtual_mass_share"]`` where the
    instance has one (checked at construction: 0 <= delta_1 <= 1), else 1/2."""
    return set_parts.extra_first(pset, problems.instance.VIRTUAL_MASS_SHARE, EQUAL_SHARE)


def virtual_masses(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 12, 12) ``M* = blockdiag(d1 m I3, d1 K, d2 m I3, d2 K)`` of each instance (module docstring):
    Erhart and Hirche's weighting of the non-squeezing generalized inverse, the object's mass m and inertia K
    about the CoM shared between virtual masses and inertias at the grasp points, d1 = ``virtual_mass_share``,
    d2 = 1 - d1. Positive semi-definite; ``L M* L^T`` is positive definite for every d1 in [0, 1]."""
    return _virtual_masses(virtual_mass_share(pset), pset.mass, pset.inertia)


def _virtual_masses(d1: np.ndarray, mass: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    eye, d2 = np.eye(3), 1.0 - d1
    return _assemble((12, 12), {(0, 0): (d1 * mass)[:, None, None] * eye, (3, 3): d1[:, None, None] * inertia,
                                (6, 6): (d2 * mass)[:, None, None] * eye, (9, 9): d2[:, None, None] * inertia})


def _assemble(shape: tuple[int, int], blocks: dict) -> np.ndarray:
    """(n, rows, cols) with each (n, h, w) array of ``blocks`` (keyed by its top-left corner) in place and +0.0
    elsewhere, entry by entry over all instances (placing a small block at once costs a loop of 3 per row)."""
    n = len(next(iter(blocks.values())))
    rows, cols = shape
    out = np.zeros((n, rows * cols))
    for (r, c), block in blocks.items():
        for i in range(block.shape[1]):
            for j in range(block.shape[2]):
                out[:, (r + i) * cols + c + j] = block[:, i, j]
    return out.reshape(n, rows, cols)


def _skew(v: np.ndarray) -> np.ndarray:
    """(n, 3, 3) skew(v) for v (n, 3): skew(v) @ b == cross(v, b)."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return S - np.swapaxes(S, -1, -2)


def _midpoint_grasp_matrix(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 6, 12) ``G = T L``: each arm's wrench taken to the midpoint of the grasp line and written in the
    ``virtual_link_frame`` (world axes where the grasps coincide), ``G_1 = [[R, 0], [R skew(-d/2), R]]``,
    ``G_2 = [[R, 0], [R skew(d/2), R]]``, d = p2 - p1. T is invertible, so ``G f = T L f``."""
    R = _link_frame(pset)
    R = np.where(np.isfinite(R), R, np.eye(3))
    RS = R @ _skew((pset.r1 - pset.r2) / 2.0)
    return _assemble((6, 12), {(0, 0): R, (3, 0): -1.0 * RS, (3, 3): R, (0, 6): R, (3, 6): 1.0 * RS, (3, 9): R})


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
    G, GM, As, scale = _motion(pset)
    b = np.einsum("nij,nj->ni", G, f) * scale
    lam = np.linalg.solve(As, b[..., None])[..., 0] * scale
    return np.einsum("nji,nj->ni", GM, lam)


def _motion(pset: problems.ProblemSet) -> tuple[np.ndarray, ...]:
    return set_parts.part(pset, "motion", lambda: _motion_parts(pset))


def _motion_factors(pset: problems.ProblemSet):
    """The LU factors of the equilibrated ``G M* G^T`` (``grade_kernels.factored``; None: numpy's solve)."""
    return set_parts.part(pset, "motion_factors", lambda: grade_kernels.factored(_motion(pset)[2]))


def _half_grasp_line(pset: problems.ProblemSet) -> np.ndarray:
    return set_parts.part(pset, "half_grasp_line", lambda: (pset.r1 - pset.r2) / 2.0)


def _grasp(pset: problems.ProblemSet) -> tuple[np.ndarray, np.ndarray]:
    return set_parts.part(pset, "grasp_line", lambda: _grasp_line(pset))


def instance_parts(pset: problems.ProblemSet, factors: bool = False) -> tuple:
    """What the internal-loading columns need of the instances alone (kept per set): ``_motion_parts``, half the
    grasp line, the link frame, and the grasp line's direction with whether the grasps are apart; with
    ``factors``, the LU factors of the compiled passes too (``_motion_factors``)."""
    if factors:
        _motion_factors(pset)
    return _motion(pset), _half_grasp_line(pset), _link_frame(pset), _grasp(pset)


def _motion_parts(pset: problems.ProblemSet) -> tuple[np.ndarray, ...]:
    """``G``, ``G M*``, the equilibrated ``G M* G^T`` and its scaling of ``motion_part`` (instance-only)."""
    G = _midpoint_grasp_matrix(pset)
    d1, mass, inertia = virtual_mass_share(pset), pset.mass, pset.inertia
    GM = np.empty((len(pset), 6, 12))
    for a in range(0, len(pset), BLOCK):  # M* (n, 12, 12) a block at a time: the same products, less memory
        b = a + BLOCK
        np.matmul(G[a:b], _virtual_masses(d1[a:b], mass[a:b], inertia[a:b]), out=GM[a:b])
    A = GM @ np.swapaxes(G, 1, 2)                                   # G M* G^T, (n, 6, 6)
    scale = 1.0 / np.sqrt(np.einsum("nii->ni", A))                  # positive: G M* G^T is positive definite
    As = A * scale[:, :, None] * scale[:, None, :]
    return G, GM, As, scale


def internal_part(pset: problems.ProblemSet, f) -> np.ndarray:
    """(n, 12) the non-squeezing internal part ``f_i = f - f_m`` of answers f (n, 12) (Erhart and Hirche 2015;
    module docstring), ``L f_i = 0``; under each instance's ``virtual_masses`` and in its own units."""
    f = np.asarray(f, dtype=float)
    return f - motion_part(pset, f)


def virtual_link_frame(pset: problems.ProblemSet) -> np.ndarray:
    """(n, 3, 3) the link frame, rows ``u, e1, e2`` (world axes, right-handed): ``u = (p2 - p1) / |p2 - p1|``
    along the grasp line, ``e1`` the unit part of the world axis least aligned with u that is normal to u,
    ``e2 = u x e1``. NaN where the grasps are closer than ``SQUEEZE_MIN_DISTANCE``."""
    return _link_frame(pset).copy()


def _link_frame(pset: problems.ProblemSet) -> np.ndarray:
    """``virtual_link_frame``, computed once per set (read-only)."""
    return set_parts.part(pset, "link_frame", lambda: _make_link_frame(pset))


def _make_link_frame(pset: problems.ProblemSet) -> np.ndarray:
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
    half = _half_grasp_line(pset)
    F1, n1, F2, n2 = f[:, 0:3], f[:, 3:6], f[:, 6:9], f[:, 9:12]
    l_F = (F2 - F1) / 2.0
    l_n = (n2 + np.cross(half, F2) - n1 + np.cross(half, F1)) / 2.0
    frame = _link_frame(pset)
    return np.concatenate([np.einsum("nij,nj->ni", frame, l_F), np.einsum("nij,nj->ni", frame, l_n)], axis=1)


def _internal_columns(pset: problems.ProblemSet, f: np.ndarray, w1: np.ndarray, w2: np.ndarray,
                      compiled: bool = False) -> dict:
    """The columns ``INTERNAL_COLUMNS`` for answers f in SI; w_i = L_i f_i (n, 6). ``compiled``: the per-row
    passes of ``grade_kernels`` (the same bits), where the operands' layout allows."""
    if compiled and len(pset):
        (G, GM, As, scale), half, frame, (u, apart) = instance_parts(pset)
        if grade_kernels.fits(f, w1, w2, G, GM, scale, half, frame, u):
            rhs = grade_kernels.motion_rhs(G, f, scale)
            lu = _motion_factors(pset)
            lam = lu.solve(rhs) if lu is not None else np.linalg.solve(As, rhs[..., None])[..., 0]
            columns = grade_kernels.internal_rows(f, lam, scale, GM, half, frame, u, apart, w1, w2)
            return {name: columns[:, k].copy() for k, name in enumerate(INTERNAL_COLUMNS)}
    out: dict[str, np.ndarray] = {}
    h = (w2 - w1) / 2.0                            # the virtual stick at the CoM, = eps for c1 = 1/2 (eq. 20)
    out["vs_force"] = row_norm(h, 0, 3)
    out["vs_torque"] = row_norm(h, 3, 6)
    fi = f - motion_part(pset, f)
    squares = fi * fi
    out["ns_force"] = np.maximum(np.sqrt(row_sum(squares, 0, 3)), np.sqrt(row_sum(squares, 6, 9)))
    out["ns_torque"] = np.maximum(np.sqrt(row_sum(squares, 3, 6)), np.sqrt(row_sum(squares, 9, 12)))
    c = virtual_link_loads(pset, fi)
    out["vl_tension"] = c[:, 0]
    out["vl_shear"] = row_norm(c, 1, 3)
    out["vl_torsion"] = np.abs(c[:, 3])
    out["vl_bending"] = row_norm(c, 4, 6)
    u, apart = _grasp(pset)
    with np.errstate(invalid="ignore"):
        squeeze = np.einsum("ni,ni->n", f[:, 0:3] - f[:, 6:9], u) / 2.0
    out["squeeze"] = np.where(apart, squeeze, np.nan)
    return out


def _grasp_line(pset: problems.ProblemSet) -> tuple[np.ndarray, np.ndarray]:
    """``u = d / |d|`` (d = p2 - p1, from grasp 1 to grasp 2) and whether ``|d| > SQUEEZE_MIN_DISTANCE``."""
    d = pset.r1 - pset.r2
    dist = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[:, None]
    return u, dist > SQUEEZE_MIN_DISTANCE


def row_sum(a: np.ndarray, start: int, stop: int) -> np.ndarray:
    """(n,) ``a[:, start:stop].sum(axis=1)`` for up to 7 columns, added column by column in the order numpy's
    reduction adds them (the same bits), without a reduction along the short axis."""
    total = a[:, start]
    for j in range(start + 1, stop):
        total = total + a[:, j]
    return total


def row_norm(a: np.ndarray, start: int, stop: int) -> np.ndarray:
    """(n,) ``np.linalg.norm(a[:, start:stop], axis=1)`` for up to 7 columns (``row_sum`` of the squares)."""
    return np.sqrt(row_sum(a[:, start:stop] * a[:, start:stop], 0, stop - start))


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


