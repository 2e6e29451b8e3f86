"""The contact conditions of an instance as constraints on f, the one place every limit-aware method takes
them from (``qp-cvxpy``, ``qp-osqp``, ``qp-qpsolvers``, ``s-inverse-qp``, through ``methods.qp_common``).

The conditions are those of ``ldbench.problems.contact`` (point contacts: the Coulomb cone and n_i = 0;
patches: Caron et al.'s contact wrench cone). Per contact i, on the components of f_i = [F_i; n_i]
(columns 6 i .. 6 i + 5 of f), written with the contact frame rows ``t1, t2, n``:

- the friction cone ``|(t1 . F, t2 . F)| <= mu n . F``: with ``cone="soc"`` as a second-order cone block
  ``A = [mu n; t1; t2]`` (on F_i), ``|A[1:] f| <= A[0] f``; with ``cone="pyramid"`` as the ``facets`` rows
  ``(cos phi_k t1 + sin phi_k t2 - mu cos(pi / m) n) . F <= 0`` of the inscribed pyramid;
- a point contact: ``n_i = 0``, three rows with lower = upper = 0;
- a patch (X = half_x, Y = half_y): the centre of pressure ``+-t1 . n_i - Y n . F <= 0``,
  ``+-t2 . n_i - X n . F <= 0`` and the eight torsional-friction rows of Caron et al. (rows 9-16 of U),
  ``s1 (Y f_x - mu tau_x) + s2 (X f_y - mu tau_y) - mu (X + Y) f_z - tau_z <= 0`` and
  ``tau_z - mu (X + Y) f_z + s1 (Y f_x + mu tau_x) + s2 (X f_y + mu tau_y) <= 0`` for s1, s2 = +-1.

Every row is homogeneous (its limits are 0 or -inf). ``unit`` gives each row the size in which its
violation is measured (phase one, least violation): the instance's force scale max(1 N, |Y_F|inf) for the
force rows, times the longer lever arm max(|r1|, |r2|, 1 mm) for the moment rows.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ldbench import problems
from ldbench.problems.contact import DEFAULT_FACETS, pyramid_angles

CONES = ("soc", "pyramid")


@dataclass(frozen=True, eq=False)
class ContactConstraints:
    """``lower <= D f <= upper`` (k rows) and, with ``cone="soc"``, second-order cones ``|A[1:] f| <= A[0] f``
    (``cones`` (c, 3, 12)). ``arm`` (k,) is the arm (0, 1) a row acts on, ``kind`` (k,) what it is
    ("friction", "moment", "cop", "yaw"), ``unit`` (k,) the size of a row's violation (module docstring)."""

    D: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    arm: np.ndarray
    kind: np.ndarray
    unit: np.ndarray
    cones: np.ndarray

    @property
    def rows(self) -> int:
        return self.D.shape[0]


_SIGNS = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])  # (s1, s2) of the yaw rows


@functools.lru_cache(maxsize=None)
def _pyramid(facets: int) -> tuple[np.ndarray, np.ndarray, float]:
    phi, cos_half = pyramid_angles(facets)
    return np.cos(phi), np.sin(phi), cos_half


def friction_pyramid_rows(cones: np.ndarray, facets: int) -> np.ndarray:
    """The facet rows (c * facets, 12) of the inscribed pyramids of cone blocks ``A = [mu n; t1; t2]``."""
    cos_phi, sin_phi, cos_half = _pyramid(int(facets))
    rows = (cos_phi[None, :, None] * cones[:, None, 1] + sin_phi[None, :, None] * cones[:, None, 2]
            - cos_half * cones[:, None, 0])
    return rows.reshape(-1, 12)


def contact_constraints(p: problems.LoadProblem, cone: str = "pyramid", facets: int = DEFAULT_FACETS) -> ContactConstraints:
    """The contact conditions of ``p`` (module docstring); ``p.contacts`` must not be None."""
    if cone not in CONES:
        raise ValueError(f"cone: {cone!r} is unknown; accepted: {', '.join(CONES)}")
    force_unit = max(1.0, float(np.abs(p.Y[:3]).max()))
    moment_unit = force_unit * max(float(np.linalg.norm(p.r1)), float(np.linalg.norm(p.r2)), 1e-3)
    blocks, kinds, cones = [], [], np.zeros((len(p.contacts) if cone == "soc" else 0, 3, 12))
    cos_phi, sin_phi, cos_half = _pyramid(int(facets))
    for i, c in enumerate(p.contacts):
        t1, t2, n = c.frame
        F, M = slice(6 * i, 6 * i + 3), slice(6 * i + 3, 6 * i + 6)
        if cone == "soc":
            cones[i, 0, F], cones[i, 1, F], cones[i, 2, F] = c.mu * n, t1, t2
        else:
            rows = np.zeros((len(cos_phi), 12))
            rows[:, F] = np.outer(cos_phi, t1) + np.outer(sin_phi, t2) - (c.mu * cos_half) * n
            blocks.append(rows)
            kinds.append(np.full(len(rows), "friction", dtype=object))
        if c.is_point:
            rows = np.zeros((3, 12))
            rows[:, M] = np.eye(3)
            blocks.append(rows)
            kinds.append(np.full(3, "moment", dtype=object))
            continue
        X, Y, mu = c.half_x, c.half_y, c.mu
        rows = np.zeros((12, 12))
        # centre of pressure: +-t1 . n_i - Y n . F <= 0, +-t2 . n_i - X n . F <= 0
        rows[0:4, F] = -np.array([Y, X, Y, X])[:, None] * n
        rows[0:4, M] = np.array([t1, t2, -t1, -t2])
        # yaw: tau_min - tau_z <= 0 and tau_z - tau_max <= 0 for every (s1, s2) (Caron et al. 2015, Prop. 2)
        force = _SIGNS[:, :1] * (Y * t1) + _SIGNS[:, 1:] * (X * t2) - (mu * (X + Y)) * n
        moment = -mu * (_SIGNS[:, :1] * t1 + _SIGNS[:, 1:] * t2) - n
        rows[4:8, F], rows[4:8, M] = force, moment
        rows[8:12, F], rows[8:12, M] = force, -moment
        blocks.append(rows)
        kinds.append(np.array(["cop"] * 4 + ["yaw"] * 8, dtype=object))
    D = np.vstack(blocks) if blocks else np.zeros((0, 12))
    kind = np.concatenate(kinds) if kinds else np.zeros(0, dtype=object)
    arm = np.concatenate([np.full(len(b), i) for i, b in zip(_arms_of(p, cone), blocks)]) if blocks else np.zeros(0, int)
    lower = np.where(kind == "moment", 0.0, -np.inf)
    unit = np.where(kind == "friction", force_unit, moment_unit)
    return ContactConstraints(D=D, lower=lower, upper=np.zeros(len(D)), arm=arm.astype(int), kind=kind,
                              unit=unit.astype(float), cones=cones)


def _arms_of(p: problems.LoadProblem, cone: str) -> list[int]:
    """The arm of each block of rows that ``contact_constraints`` appends, in order."""
    out = []
    for i, c in enumerate(p.contacts):
        out += ([i] if cone == "pyramid" else []) + [i]
    return out
