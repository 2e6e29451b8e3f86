"""``palms-random``: random boxes held between two hands by friction alone, point and patch contacts.

Each instance: a solid box of 1-10 kg with sides of 0.1-0.6 m in a uniformly random orientation R, held on
the centres of two opposite faces (one of its three axes e, drawn at random) by hands that push into it
(``Contact`` normals R e for hand 1 on the -e face, -R e for hand 2), with one friction coefficient
mu ~ U(0.2, 1) for both. Half of the instances have point contacts, half rectangular patches.

- Point contacts: the two grasp points are moved within their faces by opposite offsets (up to 5 % of
  the face's sides), so that the line through them passes through the CoM (the squeeze acts along that
  line: tilted from the normals by more than the friction angle, no squeeze can hold the box); the
  motion's moment about that line is removed (omega = 0, alpha = K^-1 (v - (v . d) d) with d the grasp line and v ~ N(0, 1.5^2) N m
  per component), because two points cannot exert a moment about the line through them.
- Patches: half-sizes 10-30 % of the face's sides (capped at 0.1 m), patch x axis along one face axis;
  the grasp points move independently (up to 20 %); omega ~ N(0, 0.5^2) rad/s, alpha ~ N(0, 1.5^2)
  rad/s^2 per component.

30 % of the instances are static; the others have a CoM acceleration ~ N(0, 1.5^2) m/s^2 per component.
Each arm i has symmetric bounds on its three force components, |F_ij| <= u_i m g, and (patches) on its
wrist torques, |n_ij| <= v_i m g |r_i|, with u_i, v_i drawn from ``BOUND_RULE``: the squeeze the friction
needs (up to m g / (2 mu) per hand and more when moving) then meets the hands' limits on a share of the
instances. The measured fractions (active contact or bound at the reference optimum, infeasible) are in
the set's metadata.
"""

from __future__ import annotations

import numpy as np

from ..contact import Contact
from ..instance import LoadProblem, ProblemError, ProblemSet
from . import box_inertia, rng_for
from .random import random_rotation

NAME = "palms-random"
DESCRIPTION = "random boxes (1-10 kg) held by friction alone, mu 0.2-1, point and patch contacts, force bounds"
OPTIONS = {"size": 500}
DEFAULT = True

G = 9.81
STATIC_FRACTION = 0.3
PATCH_FRACTION = 0.5
MU_RANGE = (0.2, 1.0)
POINT_OFFSET = 0.05  # largest offset of a point contact within its face, fraction of the face's sides
BOUND_RULE = {"force_factor": (1.5, 5.0), "torque_factor": (0.05, 0.5)}

# Measured on the reference of the default set (size 500, ldbench.bench.grade.reference): fractions of all
# instances that are feasible with a limit or contact condition active at the optimum, and certified infeasible.
FRACTIONS: dict | None = {"active": 0.88, "infeasible": 0.118, "flagged": 0.002,
                           "measured_by": "ldbench.bench.grade.reference"}


def count(size: int) -> int:
    """The number of instances ``build(size)`` makes."""
    return size


def build(size: int) -> ProblemSet:
    if size < 1:
        raise ProblemError(f"set {NAME!r}: option size={size!r} breaks the rule size >= 1")
    rng = rng_for(NAME, {"size": size})
    problems = []
    for k in range(size):
        mass = rng.uniform(1.0, 10.0)
        dims = rng.uniform(0.1, 0.6, 3)
        R = random_rotation(rng)
        K = R @ box_inertia(mass, dims) @ R.T
        axis = int(rng.integers(3))
        others = [j for j in range(3) if j != axis]
        patch = rng.uniform() < PATCH_FRACTION
        mu = rng.uniform(*MU_RANGE)
        offsets = rng.uniform(-0.2, 0.2, (2, 2)) * dims[others]
        if not patch:  # the grasp line through the CoM, tilted from the normals by a little
            offsets[0] *= POINT_OFFSET / 0.2
            offsets[1] = -offsets[0]
        grasps = []
        for side, off in zip((-1.0, 1.0), offsets):
            q = np.zeros(3)
            q[axis] = side * dims[axis] / 2
            q[others] = off
            grasps.append(R @ q)
        e = R[:, axis]
        moving = rng.uniform() >= STATIC_FRACTION
        motion = {}
        if moving:
            accel = rng.normal(0.0, 1.5, 3)
            if patch:
                motion = {"accel": accel, "omega": rng.normal(0.0, 0.5, 3), "alpha": rng.normal(0.0, 1.5, 3)}
            else:
                d = (grasps[1] - grasps[0]) / np.linalg.norm(grasps[1] - grasps[0])
                v = rng.normal(0.0, 1.5, 3)
                motion = {"accel": accel, "alpha": np.linalg.solve(K, v - (v @ d) * d)}
        if patch:
            half = np.minimum(rng.uniform(0.1, 0.3, 2) * dims[others], 0.1)
            cs = tuple(Contact(s * e, mu, half[0], half[1], R[:, others[0]]) for s in (1.0, -1.0))
        else:
            cs = (Contact(e, mu), Contact(-e, mu))
        r1, r2 = -grasps[0], -grasps[1]
        u = rng.uniform(*BOUND_RULE["force_factor"], 2)
        v = rng.uniform(*BOUND_RULE["torque_factor"], 2)
        bound = np.concatenate([
            np.full(3, u[0] * mass * G), np.full(3, v[0] * mass * G * np.linalg.norm(r1) if patch else np.inf),
            np.full(3, u[1] * mass * G), np.full(3, v[1] * mass * G * np.linalg.norm(r2) if patch else np.inf),
        ])
        problems.append(LoadProblem(
            mass=mass, inertia=K, r1=r1, r2=r2, **motion, lower=-bound, upper=bound, set=NAME,
            name=f"palms-random-{k:04d}", family=("patch" if patch else "point") + ("-moving" if moving else "-static"),
            contacts=cs,
        ))
    meta = {"construction": {"static_fraction": STATIC_FRACTION, "patch_fraction": PATCH_FRACTION,
                             "mu": list(MU_RANGE), **{k: list(v) for k, v in BOUND_RULE.items()},
                             "force_bound": "|F_ij| <= u_i m g", "torque_bound": "|n_ij| <= v_i m g |r_i| (patches)"}}
    if FRACTIONS is not None and size == OPTIONS["size"]:
        meta["fractions"] = dict(FRACTIONS)
    else:
        meta["fractions"] = "computed by bench.reference once the reference optimum exists"
    return ProblemSet(NAME, problems, meta=meta)
