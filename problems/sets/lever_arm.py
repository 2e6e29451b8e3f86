"""``lever-arm``: the lever arms |r_i| swept from 0.01 m to 100 m.

What is swept: |r_1| = |r_2| = d, log-spaced from 0.01 m to 100 m (``per_decade`` points per decade,
41 by default), for a fixed object and a fixed moving state: a 10 kg solid box of 0.4 x 0.3 x 0.2 m
(K about its centre, axis-aligned), CoM acceleration (0.4, -0.3, 0.8) m/s^2, angular velocity
(0.3, -0.2, 0.5) rad/s and angular acceleration (0.6, -0.4, -0.8) rad/s^2, no limits.
``sweep`` = d in metres. Two geometries, each its own series (``name`` = ``family``):

- ``collinear``: r1 = (d, 0, 0), r2 = (-d, 0, 0), the grasps on a line through the CoM;
- ``off-axis``: r1 = d (0.6, 0.8, 0), r2 = d (-0.48, 0.6, -0.64), two unit directions that are neither
  parallel nor opposite, so the grasp line misses the CoM.

The body is a compact box whose grasps sit on long rigid handles: the mass and inertia stay those of the
box (physically realisable, principal moments obey the triangle inequality) while the handles, taken as
massless, carry the grasp points out to 100 m.

What happens at the end: L_i = [[I, 0], [-skew(r_i), I]] has singular values s, s, 1, 1, 1/s, 1/s with
s = (|r| + sqrt(|r|^2 + 4)) / 2 (the 2 x 2 block [[1, 0], [|r|, 1]] in each plane through r), so its
2-norm condition number is

    cond(L_i) = ((|r| + sqrt(|r|^2 + 4)) / 2)^2,

2.618 at 1 m and 1.0002e4 at 100 m (stored per instance in ``extra["cond_L"]``). A unit wrist force is
then a 100 N·m moment at the CoM. Each arm holding its own share as if alone (the S-inverse with
eps = 0: n_i = c_i (Y_n + r_i x Y_F)) takes opposing wrist torques of about c_i m g |r_i| ~ 5e3 N·m at
100 m, a bending moment in the handles (the virtual link's ``vl_bending``, 5.3e3 N·m on the collinear pair at
100 m, where ``pinv`` and ``nonsqueezing`` have none); the Euclidean minimum norm (``pinv``), which adds N^2
and (N·m)^2, instead lets its wrist torques shrink like 1/|r|^2 and makes the moment by a force couple
across the 2d handle (only the twist about a collinear handle stays a wrist torque). The two answers
differ by a null-space wrench (L d = 0) that grows with |r|, and the minimum-norm one depends on the length unit.

Stresses: methods that mix N and N·m in one norm (``pinv``, unweighted QPs, ``gradient-projection``) and
any method that inverts L_i or S numerically (residual growth with cond(L_i)).
"""

from __future__ import annotations

import numpy as np

from ..instance import LoadProblem, ProblemError, ProblemSet
from . import box_inertia
from ._stress import log_point_count, log_points

NAME = "lever-arm"
DESCRIPTION = "lever arms |r_i| log-swept 0.01 m -> 100 m at fixed mass and motion; cond(L_i) ~ |r|^2 (1e4 at 100 m)"
OPTIONS = {"per_decade": 10}
DEFAULT = True

MASS = 10.0
DIMS = (0.4, 0.3, 0.2)
MOTION = {"accel": (0.4, -0.3, 0.8), "omega": (0.3, -0.2, 0.5), "alpha": (0.6, -0.4, -0.8)}
DIRECTIONS = {
    "collinear": ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)),
    "off-axis": ((0.6, 0.8, 0.0), (-0.48, 0.6, -0.64)),
}
SHORTEST, LONGEST = -2, 2  # decades: 0.01 m .. 100 m


def cond_grasp_matrix(length) -> np.ndarray:
    """The 2-norm condition number of L_i for |r_i| = ``length``: ((|r| + sqrt(|r|^2 + 4)) / 2)^2."""
    length = np.asarray(length, dtype=float)
    return ((length + np.sqrt(length * length + 4.0)) / 2.0) ** 2


def count(per_decade: int) -> int:
    """The number of instances ``build(per_decade)`` makes: every lever arm in each geometry."""
    return len(DIRECTIONS) * log_point_count(SHORTEST, LONGEST, per_decade)


def build(per_decade: int) -> ProblemSet:
    if per_decade < 1:
        raise ProblemError(f"set 'lever-arm': option per_decade={per_decade!r} breaks the rule per_decade >= 1")
    lengths = log_points(SHORTEST, LONGEST, per_decade)
    inertia = box_inertia(MASS, DIMS)
    problems = []
    for geometry, (u1, u2) in DIRECTIONS.items():
        u1, u2 = np.array(u1), np.array(u2)
        for d in lengths:
            problems.append(LoadProblem(
                mass=MASS, inertia=inertia, r1=d * u1, r2=d * u2, **MOTION,
                set=NAME, name=geometry, family=geometry, sweep=float(d),
                extra={"cond_L": cond_grasp_matrix(d)},
            ))
    meta = {
        "sweep_label": "lever arm |r_i| (m)", "sweep_unit": "m", "sweep_log": True,
        "swept": "|r_1| = |r_2|, log-spaced 0.01 m .. 100 m",
        "end": "cond(L_i) = ((|r| + sqrt(|r|^2 + 4)) / 2)^2 = 1.0002e4 at 100 m",
        "stresses": ["pinv", "gradient-projection", "qp-* (unweighted)", "numerical inversion of L_i or S"],
        "geometries": {k: [list(u1), list(u2)] for k, (u1, u2) in DIRECTIONS.items()},
        "mass": MASS, "dims": list(DIMS), "motion": {k: list(v) for k, v in MOTION.items()},
    }
    return ProblemSet(NAME, problems, meta=meta)
