"""``m-singular``: the S-inverse's matrix M moved from the proposed M towards a singular one.

What is swept: M(s) = (1 - s) M_proposed + s M_sing, with M_proposed = [-c2 L1, c1 L2] (eq. 20, c1 = c2
= 1/2 by default) and M_sing = [I, I]. ``sweep`` = 1 - s, the weight left on M_proposed, log-spaced from
1 down to 1e-16 (``per_decade`` points per decade, 33 by default). Each instance carries the M to use in
``extra["M"]`` (6, 12), for ``s-inverse[M=instance]``, on three fixed objects (one series each,
``name`` = ``family``): the ``beam`` of 10 kg held at x = -/+0.5 m, static and moving, and an
``off-axis`` 6 kg box with grasps off its principal axes, moving.

What happens at the end, and why: S = [L; M] is invertible iff det(M N) != 0 (eq. 11), with
N = [-inv(L1) L2; I] the null space of L. M_sing N = I - inv(L1) L2 = [[0, 0], [-skew(r1 - r2), 0]] is
singular for every geometry, while M_proposed N = L2. So M(s) N = (1 - s) L2 + s M_sing N is block lower
triangular with diagonal blocks (1 - s) I and, in exact arithmetic,

    det(M N) = (1 - s)^6,

1 at the start and 1e-96 at the end; its inverse has a block of size ~|r1 - r2| / (1 - s)^2, so cond(S)
grows like (1 - s)^-2 (4e8 at 1 - s = 1e-4, beyond 1 / eps_machine from 1 - s ~ 1e-8 on). The exact
answer f = inv(S) [Y; 0] then grows like |Y| |r1 - r2| / (1 - s)^2: the equations M f = 0 and L f = Y
stop having a common solution, and a solver that still answers leaves a residual L f - Y far above
round-off.

Recorded per instance (of the M actually stored, which is (1 - s) M_proposed + s M_sing rounded to
double): ``extra["det_MN"]``, det(M N) computed exactly in rational arithmetic from the stored M and the
exact null space (0 at 1 - s = 1e-16: the stored M is exactly singular there), and ``extra["cond_S"]``,
||S||_2 ||inv(S)||_2 with inv(S) computed exactly and rounded once (inf when S is exactly singular;
10 significant digits). Double-precision condition estimates saturate near 1e17; these do not.

Stresses: the S-inverse with a user-chosen M (``s-inverse[M=instance]``): it must return ``failed`` once
S is numerically singular, not a wrong f with status ``solved``, and solve accurately before that.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ..instance import LoadProblem, ProblemError, ProblemSet
from ..rigid_body import grasp_matrix
from ._stress import exact, exact_det, exact_matmul, exact_solve, log_point_count, log_points, round_significant, to_float

NAME = "m-singular"
DESCRIPTION = "S-inverse with M moved from the proposed M to the singular [I, I]; 1 - s log-swept 1 -> 1e-16"
OPTIONS = {"per_decade": 2, "c1": 0.5}
DEFAULT = True

LAST_DECADE = -16
M_SINGULAR = np.hstack([np.eye(6), np.eye(6)])

BEAM = {"mass": 10.0, "inertia": np.diag([0.1, 0.8, 0.9]), "r1": (0.5, 0.0, 0.0), "r2": (-0.5, 0.0, 0.0)}
BASES = {
    "beam-static": dict(BEAM),
    "beam-moving": dict(BEAM, accel=(0.3, 0.2, 0.1), omega=(0.1, 0.2, -0.3), alpha=(0.5, -0.2, 0.4)),
    "off-axis": {"mass": 6.0, "inertia": np.diag([0.125, 0.17, 0.205]),
                 "r1": (0.25, 0.1, -0.05), "r2": (-0.25, 0.12, 0.04),
                 "accel": (-0.5, 0.8, 0.3), "omega": (0.4, -0.3, 0.2), "alpha": (-1.0, 0.6, 0.9)},
}


def proposed_m(r1, r2, c1: float) -> np.ndarray:
    """M = [-c2 L1, c1 L2] of eq. 20 with c2 = 1 - c1."""
    return np.hstack([-(1.0 - c1) * grasp_matrix(r1), c1 * grasp_matrix(r2)])


def blended_m(r1, r2, c1: float, weight: float) -> np.ndarray:
    """M(s) = (1 - s) M_proposed + s [I, I] for ``weight`` = 1 - s."""
    return weight * proposed_m(r1, r2, c1) + (1.0 - weight) * M_SINGULAR


def exact_diagnostics(r1, r2, M) -> tuple[float, float]:
    """(det(M N), cond_2(S)) for S = [L; M], exact up to one final rounding (see the module docstring)."""
    zero, one = Fraction(0), Fraction(1)
    d = [Fraction(a) - Fraction(b) for a, b in zip(np.asarray(r1, float), np.asarray(r2, float))]
    skew_d = [[zero, -d[2], d[1]], [d[2], zero, -d[0]], [-d[1], d[0], zero]]
    # inv(L1) L2 = [[I, 0], [skew(r1 - r2), I]], exactly; M N = M2 - M1 inv(L1) L2 (eq. 11).
    D = [[one if i == j else zero for j in range(6)] for i in range(6)]
    for i in range(3):
        D[3 + i][:3] = skew_d[i]
    Mq = exact(M)
    M1D = exact_matmul([row[:6] for row in Mq], D)
    MN = [[m2 - m1d for m1d, m2 in zip(ra, row[6:])] for ra, row in zip(M1D, Mq)]
    det = float(exact_det(MN))
    S = np.vstack([np.hstack([grasp_matrix(r1), grasp_matrix(r2)]), M])
    inv = exact_solve(exact(S), exact(np.eye(12)))
    if inv is None:
        return det, float("inf")
    cond = float(np.linalg.norm(S, 2) * np.linalg.norm(to_float(inv), 2))
    return det, round_significant(cond)


def count(per_decade: int, c1: float) -> int:
    """The number of instances ``build(per_decade, c1)`` makes: every blend on each base object."""
    return len(BASES) * log_point_count(0, LAST_DECADE, per_decade)


def build(per_decade: int, c1: float) -> ProblemSet:
    if per_decade < 1:
        raise ProblemError(f"set 'm-singular': option per_decade={per_decade!r} breaks the rule per_decade >= 1")
    if not 0.0 <= c1 <= 1.0:
        raise ProblemError(f"set 'm-singular': option c1={c1!r} breaks the rule 0 <= c1 <= 1 (eq. 21)")
    weights = log_points(0, LAST_DECADE, per_decade)
    problems = []
    for base_name, base in BASES.items():
        for w in weights:
            M = blended_m(base["r1"], base["r2"], c1, float(w))
            det, cond = exact_diagnostics(base["r1"], base["r2"], M)
            problems.append(LoadProblem(
                **base, set=NAME, name=base_name, family=base_name, sweep=float(w),
                extra={"M": M, "det_MN": np.array(det), "cond_S": np.array(cond)},
            ))
    meta = {
        "sweep_label": "1 - s (weight on the proposed M)", "sweep_unit": "-", "sweep_log": True,
        "swept": "M(s) = (1 - s) M_proposed + s [I, I], 1 - s log-spaced 1 .. 1e-16",
        "end": "det(M N) = (1 - s)^6 -> 0 (the stored M is exactly singular at 1e-16); cond(S) ~ (1 - s)^-2",
        "stresses": ["s-inverse[M=instance]"], "c1": c1, "bases": list(BASES),
    }
    return ProblemSet(NAME, problems, meta=meta)
