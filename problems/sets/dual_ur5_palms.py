"""``dual-ur5-palms``: two UR5 arms carry a 3 kg box pressed between their flat tool flanges.

A non-prehensile, "hugging" carry: no handle, no gripper. The arms (example-robot-data's ``ur5``, effort
limits 150/150/150/28/28/28 N·m) stand facing each other, their bases 1.1 m apart along x and offset by
-/+0.109 m in y (arm 2 is arm 1 turned by pi about the vertical through the box centre). Each arm's
``tool0`` frame sits at the centre of one end face of a 3 kg box of 0.3 x 0.2 x 0.2 m, its z axis (the
flange normal) pointing into the box, its x axis down; the box starts level with its CoM 0.25 m above the
floor and follows the lift and turn of ``dual-panda`` and ``dual-ur5`` (0.2 m up, 30 degrees about the
world y axis in 2 s, quintic), sampled at ``rate`` Hz. The joint states, Jacobians, bias torques and
torque limits come from ``problems.arms`` as in the other arm sets; along the motion every joint stays
1.0 rad from its position limits and sigma_min(J_i) >= 0.17 (recorded in the set's metadata).

Each flange touches the box as a flat square patch (``Contact`` with half-sizes ``PATCH`` = 0.02 m: the
square inscribed in the 63 mm flange disc of ISO 9409-1-50-4-M6, rounded down) with the friction
coefficient ``mu`` (default 0.6, a rubber pad on cardboard), the patch normal along the box's x axis
(hand 1 pushes along +x_box, hand 2 along -x_box) and the patch x axis turned by ``PATCH_TURN`` = 15
degrees from the box's vertical axis towards its y axis (the square inscribed in the disc may sit at any
angle; at 0 the weight would lie on an edge of the 8-sided friction pyramid, a degenerate vertex of the
pyramid QP on which quadprog cycles and never returns); the contacts turn with the box. No bounds on f: the limits are the joint torques and the contacts. The box
stays up only if the arms squeeze it: at rest each flange must press with at least m g / (2 mu) = 24.5 N.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..contact import Contact
from ..instance import ProblemError, ProblemSet
from .lift import DURATION, sample_times

if TYPE_CHECKING:
    from .. import arms as arm_scenes

NAME = "dual-ur5-palms"
DESCRIPTION = "two UR5s carry a 3 kg box pressed between their flat flanges (friction patches), joint-torque limits"
OPTIONS = {"rate": 50.0, "mass": 3.0, "mu": 0.6}
DEFAULT = True

PATCH = 0.02
PATCH_TURN = np.deg2rad(15.0)  # the patch's x axis from the box's vertical, about the patch normal
FLANGE_INTO_BOX = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # tool z -> +x, tool x -> -z


def palms_scene(mass: float) -> "arm_scenes.Scene":
    """The two UR5s with their flanges on the end faces of the box (module docstring)."""
    from .. import (
        arms as arm_scenes,  # Pinocchio: only when the set is built, not when it is listed
    )
    return arm_scenes.symmetric_scene(
        NAME, "ur5", base1=arm_scenes.pose(None, [-0.55, -arm_scenes.UR5_SHOULDER_OFFSET, 0.0]),
        box_centre=[0.0, 0.0, 0.25], mass=mass, dims=(0.3, 0.2, 0.2), grasp_rotation=FLANGE_INTO_BOX,
        posture=[0.0, -np.pi / 2, np.pi / 2, 0.0, np.pi / 2, 0.0],
        notes={"grasp": "tool0 flanges pressed on the centres of the end faces (no handle)", "patch_half_size": PATCH})


def count(rate: float, mass: float, mu: float) -> int:
    """The number of instances ``build`` makes (the samples of the trajectory), without building the arms."""
    return len(sample_times(rate, f"set {NAME!r}", DURATION))


def build(rate: float, mass: float, mu: float) -> ProblemSet:
    if not (np.isfinite(mass) and mass > 0):
        raise ProblemError(f"set {NAME!r}: option mass={mass!r} breaks the rule mass > 0 (kg)")
    if not (np.isfinite(mu) and mu > 0):
        raise ProblemError(f"set {NAME!r}: option mu={mu!r} breaks the rule mu > 0")
    from .. import arms as arm_scenes

    scene = palms_scene(float(mass))
    times = sample_times(rate, f"set {NAME!r}", DURATION)
    motion = arm_scenes.lift_turn(scene)
    problems = []
    for p in arm_scenes.trajectory_problems(scene, motion, times, set_name=NAME, name="lift-turn", family="palms"):
        R = np.asarray(p.extra["box_pose"])[:3, :3]
        x, axis = R[:, 0], np.cos(PATCH_TURN) * R[:, 2] + np.sin(PATCH_TURN) * R[:, 1]
        contacts = (Contact(x, mu, PATCH, PATCH, axis), Contact(-x, mu, PATCH, PATCH, axis))
        problems.append(p.replace(contacts=contacts))
    meta = {"scene": scene.describe(), "mu": mu, "patch_half_size": PATCH, "patch_turn_deg": 15.0,
            "motion": {"lift_m": arm_scenes.LIFT.tolist(), "turn_axis": arm_scenes.TURN_AXIS.tolist(),
                       "turn_deg": arm_scenes.TURN_DEG, "duration_s": arm_scenes.DURATION,
                       "profile": "quintic minimum-jerk"},
            **arm_scenes.trajectory_summary(problems, scene.arms())}
    return ProblemSet(NAME, problems, meta=meta)
