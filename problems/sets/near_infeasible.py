"""``near-infeasible``: the limits of fixed instances scaled down through the edge of feasibility.

What is swept: the bounds of a base instance scaled by lambda, lower = lambda l, upper = lambda u, with
``sweep`` = lambda / lambda* in (2, 1.5, 1.2, 1.1, 1.05, 1.01, 1.001, 1 + 1e-4, 1 + 1e-6, 1, 1 - 1e-3,
0.99, 0.95, 0.9). lambda* is the smallest scale at which the base instance is feasible, the optimum of
the phase-one LP

    minimise lambda  over (f, lambda)  subject to  L f = Y,  lambda l <= f <= lambda u  (finite bounds),

stored in ``extra["lambda_star"]``, with the scale itself in ``extra["lambda"]``. The base instances
are the ``count`` instances of ``random`` with size ``count`` (random boxes, static and moving, per-arm
bounds on all twelve components; every box contains 0, so feasibility is monotone in lambda).
``name`` is the base instance; ``family`` is "feasible" (sweep > 1), "borderline" (sweep = 1: the
scaled box touches the feasible set, feasible or not by one rounding) or "infeasible" (sweep < 1).

lambda* is exact, not an LP's approximation: HiGHS (scipy.optimize.linprog) finds an optimal point; its
tight bounds are then certified in rational arithmetic from the instance's floating-point data, by KKT
multipliers that are exactly >= 0 (a lower bound on lambda*) and by a point that satisfies L f = Y and
every bound exactly (an upper bound); the two must agree. lambda* is that exact optimum rounded once to
double. It does not depend on the LP's
last bits, so the set is bit-identical on every machine, and the claims hold by construction: at sweep
1 + 1e-6 every bound has a margin of 1e-6 of its own size, at sweep 1 - 1e-3 the least violation of any f
is about 1e-3 of the active bounds.

What happens at the end: below lambda* no f satisfies L f = Y and the bounds; at 1 + 1e-6 the feasible
set is a sliver about 1e-6 |u| wide, where the optimum has at least seven active bounds.

Stresses: QP solvers near infeasibility: iteration counts, accuracy on a sliver-thin feasible set, and
honest statuses (``infeasible`` below lambda*, no ``solved`` answer that violates the limits).
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np

from ..instance import LoadProblem, ProblemError, ProblemSet
from . import random as random_set
from ._stress import exact, exact_solve

NAME = "near-infeasible"
DESCRIPTION = "limits scaled by lambda through lambda* (phase-one LP, exact); sweep = lambda / lambda* from 2 to 0.9"
OPTIONS = {"count": 8}
DEFAULT = True

SWEEP = (2.0, 1.5, 1.2, 1.1, 1.05, 1.01, 1.001, 1.0001, 1.000001, 1.0, 0.999, 0.99, 0.95, 0.9)


def _bound_rows(p: LoadProblem) -> list[tuple[int, int, float]]:
    """The finite bounds as (component j, side s, value b): s = +1 for f_j <= lambda b, -1 for f_j >= lambda b."""
    rows = [(j, 1, float(p.upper[j])) for j in range(12) if np.isfinite(p.upper[j])]
    rows += [(j, -1, float(p.lower[j])) for j in range(12) if np.isfinite(p.lower[j])]
    return rows


def _phase_one_lp(p: LoadProblem, rows, method: str) -> np.ndarray:
    from scipy.optimize import linprog
    A_ub = np.zeros((len(rows), 13))
    for i, (j, s, b) in enumerate(rows):
        A_ub[i, j], A_ub[i, 12] = s, -s * b
    A_eq = np.hstack([p.L, np.zeros((6, 1))])
    c = np.zeros(13)
    c[12] = 1.0
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(len(rows)), A_eq=A_eq, b_eq=np.array(p.Y),
                  bounds=[(None, None)] * 12 + [(0.0, None)], method=method)
    if res.status != 0:
        raise ProblemError(f"set {NAME!r}: instance {p.name!r}: the phase-one LP ended with status "
                           f"{res.status} ({res.message}); the rule is a solvable LP")
    return res.x


TIGHT, LOOSE = 1e-9, 1e-6  # relative slack of a tight bound at the LP's optimum / of every other bound


def lambda_star(p: LoadProblem, method: str = "highs") -> float:
    """The exact smallest bound scale lambda* at which ``p`` is feasible, rounded once to double.

    ``method`` is the ``scipy.optimize.linprog`` method that finds an optimal point; its tight bounds are
    then certified in rational arithmetic from the instance's floating-point data:

    - dual: multipliers y, mu >= 0 on the tight bounds with L^T y + sum mu_i s_i e_j = 0 and
      sum mu_i s_i b_i = 1 (the KKT conditions of the phase-one LP), which prove lambda* >= -y^T Y;
    - primal: the point with L f = Y, the tight bounds as equalities and, where the optimum is a face
      rather than a vertex, the remaining components fixed at the LP's values; it satisfies every bound,
      which proves lambda* <= its lambda.

    The two bounds must be equal, so every LP method gives the same bits. Raises ``ProblemError`` when the
    instance has too few finite bounds, a bound box that excludes 0, or an LP answer whose tight bounds
    fail the exact certificate.
    """
    rows = _bound_rows(p)
    if len(rows) < 7:
        raise ProblemError(f"set {NAME!r}: instance {p.name!r} has {len(rows)} finite bounds; the rule is at "
                           "least 7 (a vertex of the phase-one LP has 7 tight bounds)")
    if (p.lower > 0).any() or (p.upper < 0).any():
        raise ProblemError(f"set {NAME!r}: instance {p.name!r}: the bound box excludes f = 0; the rule is "
                           "lower <= 0 <= upper (so that feasibility is monotone in lambda)")
    x = _phase_one_lp(p, rows, method)

    def fail(why: str) -> ProblemError:
        return ProblemError(f"set {NAME!r}: instance {p.name!r}: lambda* cannot be certified exactly ({why})")

    lam = x[12]
    if not lam > 0:
        raise fail(f"the LP gives lambda* = {lam!r}; the rule is lambda* > 0")
    size = np.array([abs(b) for _, _, b in rows]) * lam
    slack = np.array([-s * (x[j] - lam * b) for j, s, b in rows]) / np.maximum(size, np.finfo(float).tiny)
    tight = np.flatnonzero(slack <= TIGHT)
    if not 1 <= tight.size <= 7 or (slack[slack > TIGHT] < LOOSE).any():
        raise fail(f"{tight.size} tight bounds, smallest other relative slack {slack[slack > TIGHT].min():.3g}")
    # Rows of the equality system in (f, lambda): L f = Y, then s (f_j - lambda b) = 0 per tight bound.
    K = exact(np.hstack([p.L, np.zeros((6, 1))]))
    for i in tight:
        j, s, b = rows[i]
        row = [Fraction(0)] * 13
        row[j], row[12] = Fraction(s), -s * Fraction(b)
        K.append(row)
    Y = exact(p.Y)

    # Dual certificate: K^T (y, mu) = -e_lambda, solved through the normal equations, then checked exactly.
    G = [list(col) for col in zip(*K)]
    target = [Fraction(0)] * 12 + [Fraction(-1)]
    normal = [[sum((G[r][a] * G[r][b] for r in range(13)), Fraction(0)) for b in range(len(K))] for a in range(len(K))]
    u = exact_solve(normal, [[sum((G[r][a] * target[r] for r in range(13)), Fraction(0))] for a in range(len(K))])
    if u is None:
        raise fail("the tight bounds and L are linearly dependent")
    u = [v[0] for v in u]
    if any(sum((G[r][a] * u[a] for a in range(len(K))), Fraction(0)) != target[r] for r in range(13)):
        raise fail("no KKT multipliers on the tight bounds")
    if any(m < 0 for m in u[6:]):
        raise fail("a KKT multiplier is negative")
    lower_bound = -sum((yi * Yi for yi, Yi in zip(u[:6], Y)), Fraction(0))

    # Primal certificate: complete the system with components fixed at the LP's values (float rank choice).
    system = np.array([[float(v) for v in row] for row in K])
    rhs = Y + [Fraction(0)] * tight.size
    for j in range(12):
        if system.shape[0] == 13:
            break
        candidate = np.vstack([system, np.eye(13)[j]])
        if np.linalg.matrix_rank(candidate) == candidate.shape[0]:
            system = candidate
            K.append([Fraction(int(k == j)) for k in range(13)])
            rhs.append(Fraction(float(x[j])))
    point = exact_solve(K, [[v] for v in rhs])
    if point is None:
        raise fail("the completed vertex system is singular")
    f, lam_q = [v[0] for v in point[:12]], point[12][0]
    if any(s * (f[j] - lam_q * Fraction(b)) > 0 for j, s, b in rows):
        raise fail("the primal point breaks a bound")
    if lam_q != lower_bound:
        raise fail(f"primal {float(lam_q)!r} != dual {float(lower_bound)!r}")
    return float(lam_q)


def _family(sweep: float) -> str:
    return "feasible" if sweep > 1.0 else ("borderline" if sweep == 1.0 else "infeasible")


def count(count: int) -> int:
    """The number of instances ``build(count)`` makes: every bound scale on each base instance."""
    return count * len(SWEEP)


def build(count: int) -> ProblemSet:
    if count < 1:
        raise ProblemError(f"set {NAME!r}: option count={count!r} breaks the rule count >= 1")
    bases = random_set.build(size=count)
    problems = []
    stars = {}
    for base in bases:
        star = lambda_star(base)
        stars[base.name] = star
        for sweep in SWEEP:
            lam = sweep * star
            problems.append(base.replace(
                lower=lam * base.lower, upper=lam * base.upper, set=NAME, family=_family(sweep), sweep=sweep,
                extra={"lambda_star": np.array(star), "lambda": np.array(lam)},
            ))
    meta = {
        "sweep_label": "bound scale lambda / lambda*", "sweep_unit": "-", "sweep_log": False, "sweep_around": 1.0,
        "swept": "bounds scaled by lambda = sweep * lambda*, sweep 2 .. 0.9",
        "end": "infeasible below sweep 1; feasible set ~1e-6 |u| wide at 1 + 1e-6",
        "stresses": ["qp-cvxpy", "qp-osqp", "qp-qpsolvers", "s-inverse-qp", "least-violation fallbacks"],
        "base_set": {"set": random_set.NAME, "size": count}, "lambda_star": stars,
        "lambda_star_rule": "exact optimum of the phase-one LP, certified in rational arithmetic",
    }
    return ProblemSet(NAME, problems, meta=meta)
