"""``lift``: a lift-and-turn trajectory.

A 4 kg box of 0.6 x 0.3 x 0.2 m, held at the centres of its two small faces (grasps at -/+0.3 m along its
long axis), is lifted 0.3 m and turned 30 degrees about the horizontal world y axis along a quintic
minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = t / T, T = 2 s. Instances are sampled
at ``rate`` Hz (1 kHz by default, t = 0 ... T inclusive); velocities and accelerations are the analytic
derivatives of the profile. All instances share the trajectory's name.
"""

from __future__ import annotations

import numpy as np

from ..instance import LoadProblem, ProblemError, ProblemSet
from . import box_inertia

NAME = "lift"
DESCRIPTION = "4 kg box lifted 0.3 m and turned 30 deg in 2 s (quintic), sampled at `rate` Hz"
OPTIONS = {"rate": 1000.0}
DEFAULT = True

MASS = 4.0
DIMS = (0.6, 0.3, 0.2)
HEIGHT = 0.3
ANGLE = np.deg2rad(30.0)
DURATION = 2.0
GRASPS_BODY = (np.array([-0.3, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]))


def quintic(t, duration: float):
    """Minimum-jerk profile s, s', s'' at times t (s goes 0 -> 1 with zero velocity and acceleration at the ends)."""
    tau = np.clip(np.asarray(t, dtype=float) / duration, 0.0, 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / duration
    dds = 60 * tau * (1 - tau) * (1 - 2 * tau) / duration**2
    return s, ds, dds


def rot_y(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def sample_count(rate: float, owner: str, duration: float = DURATION) -> int:
    """How many samples ``sample_times`` gives, computed without making them (so that a limit on the size
    of a set can refuse a huge rate before anything is allocated)."""
    if not np.isfinite(rate) or rate <= 0:
        raise ProblemError(f"{owner}: option rate={rate!r} breaks the rule rate > 0 (Hz)")
    count = int(np.floor(duration * rate + 1e-9)) + 1
    if count < 2:
        raise ProblemError(f"{owner}: option rate={rate!r} gives fewer than 2 samples in {duration} s; "
                           f"the rule is rate >= {1 / duration} Hz")
    return count


def sample_times(rate: float, owner: str, duration: float = DURATION) -> np.ndarray:
    """t = 0, 1/rate, ... up to ``duration`` inclusive (at least two samples)."""
    return np.arange(sample_count(rate, owner, duration)) / rate


def count(rate: float) -> int:
    """The number of instances ``build(rate)`` makes: t = 0, 1/rate, ... up to the duration inclusive."""
    if not np.isfinite(rate) or rate <= 0:
        raise ProblemError(f"set 'lift': option rate={rate!r} breaks the rule rate > 0 (Hz)")
    return int(np.floor(DURATION * rate + 1e-9)) + 1


def build(rate: float) -> ProblemSet:
    if not np.isfinite(rate) or rate <= 0:
        raise ProblemError(f"set 'lift': option rate={rate!r} breaks the rule rate > 0 (Hz)")
    count = int(np.floor(DURATION * rate + 1e-9)) + 1
    times = np.arange(count) / rate
    s, ds, dds = quintic(times, DURATION)
    K_body = box_inertia(MASS, DIMS)
    axis = np.array([0.0, 1.0, 0.0])
    problems = []
    for t, si, dsi, ddsi in zip(times, s, ds, dds):
        R = rot_y(ANGLE * si)
        problems.append(LoadProblem(
            mass=MASS, inertia=R @ K_body @ R.T,
            r1=-R @ GRASPS_BODY[0], r2=-R @ GRASPS_BODY[1],
            accel=[0.0, 0.0, HEIGHT * ddsi], omega=ANGLE * dsi * axis, alpha=ANGLE * ddsi * axis,
            set=NAME, name="lift-turn", family="trajectory", t=float(t),
        ))
    meta = {"mass": MASS, "dims": list(DIMS), "height": HEIGHT, "angle_deg": 30.0, "duration": DURATION,
            "profile": "quintic minimum-jerk", "turn_axis": axis.tolist()}
    return ProblemSet(NAME, problems, meta=meta)
