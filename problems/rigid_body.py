"""Rigid-body model of the held object (paper eqs. 3-7).

Every function accepts one instance or a batch: a trailing (3,) vector in, or an (n, 3) array of them,
with no Python loop over n. Conventions (DESIGN section 2): ``r_i = c - p_i`` points from the grasp point
to the centre of mass, ``skew(a) @ b == np.cross(a, b)``, ``L_i = [[I, 0], [-skew(r_i), I]]``.
"""

from __future__ import annotations

import numpy as np

STANDARD_GRAVITY = np.array([0.0, 0.0, -9.81])


def _as_vectors(a, name: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[-1:] != (3,) or a.ndim > 2:
        raise ValueError(f"{name}: expected shape (3,) or (n, 3), got {a.shape}")
    return a


def skew(a) -> np.ndarray:
    """Cross-product matrix: ``skew(a) @ b == np.cross(a, b)``; (3,) -> (3, 3), (n, 3) -> (n, 3, 3)."""
    a = _as_vectors(a, "a")
    out = np.zeros(a.shape[:-1] + (3, 3))
    x, y, z = a[..., 0], a[..., 1], a[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def _block(r, sign: float) -> np.ndarray:
    r = _as_vectors(r, "r")
    out = np.zeros(r.shape[:-1] + (6, 6))
    idx = np.arange(6)
    out[..., idx, idx] = 1.0
    out[..., 3:, :3] = sign * skew(r)
    return out


def grasp_matrix(r) -> np.ndarray:
    """L_i of eq. 7: maps arm i's wrench at its grasp point to the equivalent wrench at the CoM."""
    return _block(r, -1.0)


def grasp_matrix_inv(r) -> np.ndarray:
    """Analytic inverse of L_i: ``[[I, 0], [skew(r_i), I]]`` (det L_i = 1, never inverted numerically)."""
    return _block(r, +1.0)


def stacked_grasp_matrix(r1, r2) -> np.ndarray:
    """L = [L1 L2] of eq. 6: (6, 12), or (n, 6, 12) for batches."""
    return np.concatenate([grasp_matrix(r1), grasp_matrix(r2)], axis=-1)


def null_space(r1, r2) -> np.ndarray:
    """N = [-inv(L1) L2; I] (12, 6), a basis of the null space of L; inv(L1) L2 = [[I, 0], [skew(r1 - r2), I]]."""
    r1 = _as_vectors(r1, "r1")
    r2 = _as_vectors(r2, "r2")
    d = grasp_matrix_inv(np.asarray(r1) - np.asarray(r2))
    eye = np.broadcast_to(np.eye(6), d.shape)
    return np.concatenate([-d, eye], axis=-2)


def object_wrench(mass, inertia, accel=None, omega=None, alpha=None, gravity=None) -> np.ndarray:
    """Y of eq. 4: ``[m (a - g); K alpha + omega x (K omega)]``; (6,), or (n, 6) for batches.

    ``mass`` is a scalar or (n,), ``inertia`` (3, 3) or (n, 3, 3) about the CoM in the world frame,
    ``accel``, ``omega``, ``alpha``, ``gravity`` (3,) or (n, 3); missing motion terms are zero and
    ``gravity`` defaults to (0, 0, -9.81).
    """
    mass = np.asarray(mass, dtype=float)
    inertia = np.asarray(inertia, dtype=float)
    lead = inertia.shape[:-2]
    zeros = np.zeros(lead + (3,))
    accel = zeros if accel is None else _as_vectors(accel, "accel")
    omega = zeros if omega is None else _as_vectors(omega, "omega")
    alpha = zeros if alpha is None else _as_vectors(alpha, "alpha")
    gravity = STANDARD_GRAVITY if gravity is None else _as_vectors(gravity, "gravity")
    force = mass[..., None] * (accel - gravity)
    k_omega = np.einsum("...ij,...j->...i", inertia, omega)
    torque = np.einsum("...ij,...j->...i", inertia, alpha) + np.cross(omega, k_omega)
    return np.concatenate(np.broadcast_arrays(force, torque), axis=-1)
