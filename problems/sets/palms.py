"""``palms``: the hand-checkable contact grasp, a box pressed between two vertical palms.

A 2 kg box of 0.4 x 0.2 x 0.2 m (K = m/12 diag(0.08, 0.2, 0.2) kg m^2), its CoM at the origin, is held
by two hands that press on its end faces at x = -/+a, a = 0.2 m (r1 = (a, 0, 0), r2 = (-a, 0, 0)): hand 1
pushes along +x, hand 2 along -x (``Contact`` normals n1 = +x, n2 = -x). The hands cannot pull or grip:
the box stays up only by friction.

The minimum squeeze, by hand. With point contacts, ``L f = Y`` reads F1 + F2 = Y_F and
``a x^ x (F2 - F1) = Y_n - (n1 + n2)`` with n_i = 0 (a point contact carries no moment). Since
x^ x v = (0, -v_z, v_y), the x component of Y_n must vanish (two points on the x axis cannot roll the box
about that axis), and the tangential components are fixed: F2z - F1z = -Y_ny / a, F2y - F1y = Y_nz / a.
Only F1x - F2x is free: with Y_Fx = 0 both normal forces equal the squeeze s = F1x = -F2x. The cost
``1/2 |f|^2`` is a constant plus s^2, and the cone |F_t,i| <= mu s asks s >= |F_t,i| / mu, so the
minimum-norm answer is the minimum squeeze

    s* = max_i |F_t,i| / mu.

- ``static`` (mu = 0.5): F_t,i = (0, 0, m g / 2), 9.81 N each; s* = 9.81 / 0.5 = 19.62 N per palm.
- ``lifted`` (a = 2 m/s^2 up): F_t,i = m (g + a) / 2 = 11.81 N; s* = 23.62 N.
- ``turned`` (alpha = 20 rad/s^2 about the vertical z): Y_nz = K_zz alpha = 0.6667 N m, so F_iy = -/+
  Y_nz / (2 a) = -/+1.6667 N and |F_t,i| = sqrt(9.81^2 + 1.6667^2) = 9.9506 N; s* = 19.901 N.
- ``static-mu0.3-fmax40``: mu = 0.3 needs s* = 9.81 / 0.3 = 32.7 N, within |F_ix| <= 40 N.
- ``static-mu0.3-fmax30``: the same with |F_ix| <= 30 N < 32.7 N: infeasible (no squeeze is both
  enough and allowed).
- ``rolled`` (alpha = 10 rad/s^2 about x, Y_nx = K_xx alpha = 0.1333 N m): infeasible with point contacts,
  whatever the squeeze.
- ``static-patch``: the palms as 0.08 x 0.08 m patches (half-sizes 0.04 m, x axis vertical). The friction
  condition on the resultant does not involve the moments, so s >= 19.62 N still, and the answer of
  ``static`` with n_i = 0 meets the centre-of-pressure and yaw conditions (tau = 0; the yaw bound asks
  mu (X + Y) s >= Y |F_t|, weaker than mu s >= |F_t|): s* = 19.62 N again. A patch helps against
  twisting loads, not against gravity.
- ``rolled-patch``: ``rolled`` with the patches. The moment about x is now carried by torsional friction:
  each palm twists by tau_z = +-Y_nx / 2 = +-0.0667 N m (the even split is the least-norm one), within
  Caron et al.'s yaw bounds, which here (f_x = -/+9.81 N along the vertical t1, f_y = tau_x = tau_y = 0)
  read |tau_z| <= mu (X + Y) s - Y |f_x| = 0.04 s - 0.392 N m: 0.392 N m at s = 19.62 N. The friction on
  the resultant still asks s >= 19.62 N, so s* = 19.62 N.

The inscribed 8-sided pyramid: the contact frame's t1 is vertical (for a point contact the default
tangent of ``problems.contact``, for the patches ``axis_x`` = z), so in ``static`` and ``lifted`` the
tangential force lies on a vertex of the pyramid and the pyramid costs nothing; in ``turned`` it is
9.64 degrees off the vertex, and the pyramid needs s = |F_t| cos(22.5 - 9.64 deg) / (mu cos 22.5 deg)
= 21.001 N, 5.5 % more than the cone.

Methods that do not squeeze (``pinv``, the S-inverse with eps = 0) give s = 0 and slip on every instance.
"""

from __future__ import annotations

import numpy as np

from ..contact import Contact
from ..instance import LoadProblem, ProblemSet
from . import box_inertia

NAME = "palms"
DESCRIPTION = "2 kg box pressed between two palms (friction only): static, lifted, turned, rolled; hand-checkable"
OPTIONS: dict = {}
DEFAULT = True

MASS = 2.0
DIMS = (0.4, 0.2, 0.2)
HALF = 0.2                      # a: the palms at x = -/+a
PATCH = 0.04                    # half-sizes of the palm patches (m)
VERTICAL = np.array([0.0, 0.0, 1.0])

# name: (mu, patch, motion, bound on |F_1x|, |F_2x| (N) or None, minimum squeeze s* (N), inf if infeasible)
INSTANCES = {
    "static": (0.5, False, {}, None, 19.62),
    "lifted": (0.5, False, {"accel": [0.0, 0.0, 2.0]}, None, 23.62),
    "turned": (0.5, False, {"alpha": [0.0, 0.0, 20.0]}, None, float(np.hypot(9.81, 2.0 / 3.0 / 0.4) / 0.5)),
    "static-mu0.3-fmax40": (0.3, False, {}, 40.0, 32.7),
    "static-mu0.3-fmax30": (0.3, False, {}, 30.0, np.inf),
    "rolled": (0.5, False, {"alpha": [10.0, 0.0, 0.0]}, None, np.inf),
    "static-patch": (0.5, True, {}, None, 19.62),
    "rolled-patch": (0.5, True, {"alpha": [10.0, 0.0, 0.0]}, None, 19.62),
}


def contacts(mu: float, patch: bool) -> tuple[Contact, Contact]:
    """The two palms: hand 1 pushes along +x, hand 2 along -x."""
    if patch:
        return (Contact([1.0, 0.0, 0.0], mu, PATCH, PATCH, VERTICAL), Contact([-1.0, 0.0, 0.0], mu, PATCH, PATCH, VERTICAL))
    return Contact([1.0, 0.0, 0.0], mu), Contact([-1.0, 0.0, 0.0], mu)


def count() -> int:
    """The number of instances ``build`` makes."""
    return len(INSTANCES)


def build() -> ProblemSet:
    problems = []
    for name, (mu, patch, motion, fmax, squeeze) in INSTANCES.items():
        lower = upper = None
        if fmax is not None:
            upper, lower = np.full(12, np.inf), np.full(12, -np.inf)
            upper[[0, 6]], lower[[0, 6]] = fmax, -fmax
        problems.append(LoadProblem(
            mass=MASS, inertia=box_inertia(MASS, DIMS), r1=[HALF, 0.0, 0.0], r2=[-HALF, 0.0, 0.0], lower=lower,
            upper=upper, set=NAME, name=name, family="patch" if patch else "point", contacts=contacts(mu, patch),
            extra={"min_squeeze": np.array(squeeze)}, **motion))
    meta = {"box": {"mass": MASS, "dims": list(DIMS)}, "palms_at": HALF, "patch_half_size": PATCH,
            "min_squeeze_rule": "s* = max_i |F_t,i| / mu (module docstring); extra['min_squeeze'] = inf: infeasible",
            "instances": list(INSTANCES)}
    return ProblemSet(NAME, problems, meta=meta)
