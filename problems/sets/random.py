"""``random``: a few thousand random box-shaped objects held on opposite faces.

Each instance: a solid box of 1-20 kg with sides of 0.1-1.0 m in a uniformly random orientation (K from the
box dimensions, rotated into the world frame); the two grasps on the centres of two opposite faces, each
moved within its face by up to 30 % of the face's sides; 30 % of the instances static, the rest moving
(linear acceleration ~ N(0, 1.5^2) m/s^2, angular velocity ~ N(0, 1) rad/s and angular acceleration
~ N(0, 2^2) rad/s^2 per component). Each arm i has symmetric bounds on its three force components,
|F_ij| <= u_i m g, and on its three wrist-torque components, |n_ij| <= v_i m g |r_i|, with the capacity
factors u_i, v_i drawn per instance from the ranges in ``BOUND_RULE``. The rule was tuned so that in the
reference optimum about a quarter of the instances have an active bound and a few percent are
infeasible; the measured fractions are in the set's metadata (``fractions``).
"""

from __future__ import annotations

import math

import numpy as np

from ..instance import ProblemError, ProblemSet
from . import box_inertia, rng_for

NAME = "random"
DESCRIPTION = "random boxes (1-20 kg, 0.1-1 m), grasps on opposite faces, static and moving, per-arm bounds"
OPTIONS = {"size": 2000}
DEFAULT = True

G = 9.81
STATIC_FRACTION = 0.3
BOUND_RULE = {"force_factor": (0.4, 1.4), "torque_factor": (0.05, 0.8)}

# Measured on the reference optimum of the default set (bench.reference), size 2000: fractions of all
# instances that are feasible with a limit active at the optimum, and that are certified infeasible.
FRACTIONS = {"active": 0.2835, "infeasible": 0.039, "flagged": 0.0, "measured_by": "ldbench.bench.grade.reference"}


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly distributed rotation matrix (normalised Gaussian quaternion)."""
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def count(size: int) -> int:
    """The number of instances ``build(size)`` makes."""
    return size


def _draws(rng: np.random.Generator):
    """One instance's random numbers, drawn in the set's fixed order (every instance consumes the stream
    in this order, so instance k depends on the draws of instances 0 .. k-1 too)."""
    mass = rng.uniform(1.0, 20.0)
    dims = rng.uniform(0.1, 1.0, 3)
    R = random_rotation(rng)
    axis = int(rng.integers(3))
    offsets = rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)
    moving = rng.uniform() >= STATIC_FRACTION
    motion = (rng.normal(0.0, 1.5, 3), rng.normal(0.0, 1.0, 3), rng.normal(0.0, 2.0, 3)) if moving else None
    u = rng.uniform(*BOUND_RULE["force_factor"], 2)
    v = rng.uniform(*BOUND_RULE["torque_factor"], 2)
    return mass, dims, R, axis, offsets, motion, u, v


def build(size: int) -> ProblemSet:
    return build_slice(0, size, size)


def build_slice(start: int, stop: int, size: int) -> ProblemSet:
    """Instances ``start`` to ``stop - 1`` of ``build(size)``, bit for bit: the random numbers of the
    instances before ``start`` are drawn (and dropped), nothing else of them is computed."""
    if size < 1:
        raise ProblemError(f"set 'random': option size={size!r} breaks the rule size >= 1")
    rng = rng_for(NAME, {"size": size})
    for _ in range(start):
        _draws(rng)
    n = stop - start
    cols = {"mass": np.empty(n), "inertia": np.empty((n, 3, 3)), "r1": np.empty((n, 3)), "r2": np.empty((n, 3)),
            "accel": np.zeros((n, 3)), "omega": np.zeros((n, 3)), "alpha": np.zeros((n, 3)),
            "upper": np.empty((n, 12))}
    upper = cols["upper"]
    moving_rows = np.zeros(n, dtype=bool)
    for j in range(n):
        mass, dims, R, axis, offsets, motion, u, v = _draws(rng)
        others = [i for i in range(3) if i != axis]
        grasps = []
        for side, offset in zip((-1.0, 1.0), offsets):
            p = np.zeros(3)
            p[axis] = side * dims[axis] / 2
            p[others] = offset * dims[others]
            grasps.append(R @ p)
        if motion is not None:
            moving_rows[j] = True
            cols["accel"][j], cols["omega"][j], cols["alpha"][j] = motion
        r1, r2 = -grasps[0], -grasps[1]
        # |F_ij| <= u_i m g, |n_ij| <= v_i m g |r_i| (|r| = sqrt(r . r), as np.linalg.norm computes it)
        bound = upper[j]
        bound[0:3], bound[3:6] = u[0] * mass * G, v[0] * mass * G * math.sqrt(r1.dot(r1))
        bound[6:9], bound[9:12] = u[1] * mass * G, v[1] * mass * G * math.sqrt(r2.dot(r2))
        cols["mass"][j] = mass
        cols["inertia"][j] = R @ box_inertia(mass, dims) @ R.T
        cols["r1"][j], cols["r2"][j] = r1, r2
    cols["lower"] = -upper
    cols["set"] = np.full(n, NAME)
    cols["name"] = np.array([f"random-{k:05d}" for k in range(start, stop)], dtype=str)
    cols["family"] = np.where(moving_rows, "moving", "static")
    meta = {"construction": {"static_fraction": STATIC_FRACTION, **{k: list(v) for k, v in BOUND_RULE.items()},
                             "force_bound": "|F_ij| <= u_i m g", "torque_bound": "|n_ij| <= v_i m g |r_i|"}}
    if FRACTIONS is not None and size == OPTIONS["size"]:
        meta["fractions"] = dict(FRACTIONS)
    else:
        meta["fractions"] = "computed by bench.reference once the reference optimum exists"
    return ProblemSet.from_arrays(NAME, cols, meta=meta)
