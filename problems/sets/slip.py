"""``slip``: the friction coefficient swept down through the smallest value that still holds the box.

What is swept: mu, on the ``palms`` geometry (point contacts with normals +-x at x = -/+0.2 m, a box of
0.4 x 0.2 x 0.2 m) with a bound ``|F_ix| <= fmax`` on each hand's pushing force, in four series (``name``):
a 2 kg box static, lifted (2 m/s^2 up) and turned (20 rad/s^2 about the vertical), each with fmax = 30 N,
and a 5 kg box static with fmax = 60 N. ``sweep`` = mu / mu* in (2, 1.5, 1.2, 1.1, 1.05, 1.01, 1.001,
1 + 1e-6, 1, 1 - 1e-6, 0.999, 0.99, 0.95, 0.9, 0.8, 0.5).

The threshold mu*, exact. As derived in ``palms``, two point contacts on the x axis leave only the squeeze
s = F1x = -F2x free (Y_Fx = 0 in every series); the tangential forces F_t,i are fixed by the motion, and
the instance is feasible iff some s satisfies |F_t,i| / mu <= s <= fmax, i.e.

    mu >= mu* = max_i |F_t,i| / fmax.

Static 2 kg: 9.81 / 30 = 0.327; lifted: 11.81 / 30 = 0.39367; turned: sqrt(9.81^2 + 1.6667^2) / 30 =
0.33169; static 5 kg: 24.525 / 60 = 0.40875. ``extra["mu_star"]`` holds mu* (computed from the instance's
own F_t,i), ``extra["mu_star_pyramid"]`` the threshold of the inscribed 8-sided pyramid,
``mu* max_k cos(psi_i - phi_k) / cos(pi / 8)`` with psi_i the direction of F_t,i in the contact frame and
phi_k the facet normals (equal to mu* when F_t,i lies on a vertex: the static and lifted series), and
``extra["mu"]`` the instance's mu. ``family``: "feasible" (sweep > 1), "borderline" (sweep = 1, feasible
or not by one rounding), "infeasible" (sweep < 1).

What happens at the end: below mu* every hand would have to push harder than fmax to keep the box from
slipping; at 1 + 1e-6 the squeeze has a window of 1e-6 fmax.

Stresses: the contact-aware methods' verdicts at the threshold (``infeasible`` exactly below it, no slipping
``solved`` answer), and the pyramid's conservatism (pyramid methods give up between mu* and its own
threshold on the turned series).
"""

from __future__ import annotations

import math

import numpy as np

from ..contact import DEFAULT_FACETS, pyramid_angles
from ..instance import LoadProblem, ProblemSet
from . import box_inertia
from . import palms

NAME = "slip"
DESCRIPTION = "mu swept down through the least mu* that holds the box within the force bounds (exact, per series)"
OPTIONS: dict = {}
DEFAULT = True

SWEEP = (2.0, 1.5, 1.2, 1.1, 1.05, 1.01, 1.001, 1.000001, 1.0, 0.999999, 0.999, 0.99, 0.95, 0.9, 0.8, 0.5)
# series: (mass (kg), motion, fmax (N))
SERIES = {
    "static-2kg": (2.0, {}, 30.0),
    "lifted-2kg": (2.0, {"accel": [0.0, 0.0, 2.0]}, 30.0),
    "turned-2kg": (2.0, {"alpha": [0.0, 0.0, 20.0]}, 30.0),
    "static-5kg": (5.0, {}, 60.0),
}


def tangential_forces(p: LoadProblem) -> np.ndarray:
    """F_t,i (2, 3) of two point contacts on the x axis (module docstring): F1 + F2 = Y_F and
    a x^ x (F2 - F1) = Y_n, the x components (the squeeze) set to 0."""
    a = p.r1[0]
    YF, Yn = p.Y[:3], p.Y[3:]
    half = YF / 2.0
    diff = np.array([0.0, Yn[2] / a, -Yn[1] / a])  # F2 - F1, tangential part
    F1, F2 = half - diff / 2.0, half + diff / 2.0
    F1[0] = F2[0] = 0.0
    return np.array([F1, F2])


def thresholds(p: LoadProblem, fmax: float, facets: int = DEFAULT_FACETS) -> tuple[float, float]:
    """(mu*, mu* of the inscribed pyramid with ``facets`` sides) of instance ``p``."""
    phi, cos_half = pyramid_angles(facets)
    exact, pyramid = 0.0, 0.0
    for c, Ft in zip(p.contacts, tangential_forces(p)):
        fx, fy = c.frame[0] @ Ft, c.frame[1] @ Ft
        exact = max(exact, math.hypot(fx, fy) / fmax)
        pyramid = max(pyramid, float((np.cos(phi) * fx + np.sin(phi) * fy).max()) / (cos_half * fmax))
    return exact, pyramid


def _family(sweep: float) -> str:
    return "feasible" if sweep > 1.0 else ("borderline" if sweep == 1.0 else "infeasible")


def count() -> int:
    """The number of instances ``build`` makes: every sweep value in each series."""
    return len(SERIES) * len(SWEEP)


def build() -> ProblemSet:
    problems = []
    stars = {}
    for name, (mass, motion, fmax) in SERIES.items():
        upper, lower = np.full(12, np.inf), np.full(12, -np.inf)
        upper[[0, 6]], lower[[0, 6]] = fmax, -fmax
        base = LoadProblem(mass=mass, inertia=box_inertia(mass, palms.DIMS), r1=[palms.HALF, 0.0, 0.0],
                           r2=[-palms.HALF, 0.0, 0.0], lower=lower, upper=upper, set=NAME, name=name,
                           contacts=palms.contacts(1.0, False), **motion)
        star, star_pyramid = thresholds(base, fmax)
        stars[name] = {"mu_star": star, "mu_star_pyramid": star_pyramid, "fmax": fmax}
        for sweep in SWEEP:
            mu = sweep * star
            problems.append(base.replace(
                contacts=palms.contacts(mu, False), family=_family(sweep), sweep=sweep,
                extra={"mu_star": np.array(star), "mu_star_pyramid": np.array(star_pyramid), "mu": np.array(mu)}))
    meta = {
        "sweep_label": "friction coefficient mu / mu*", "sweep_unit": "-", "sweep_log": False,
        "swept": "mu = sweep * mu*, sweep 2 .. 0.5, point contacts on the palms geometry with |F_ix| <= fmax",
        "end": "below mu* no squeeze within fmax holds the box",
        "stresses": ["qp-cvxpy", "qp-osqp", "qp-qpsolvers", "s-inverse-qp", "contact verdicts at the threshold"],
        "thresholds": stars, "threshold_rule": "mu* = max_i |F_t,i| / fmax (module docstring)",
    }
    return ProblemSet(NAME, problems, meta=meta)
