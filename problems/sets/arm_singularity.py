"""``arm-singularity``: both arms stretched towards their elbow singularity while holding the box still.

What is swept: the scene of ``dual-ur5`` (option ``robot="ur5"``, the default) or ``dual-panda``
(``robot="panda"``) holds its box at rest in its start pose, and the two bases are moved apart
symmetrically. Each arm keeps its tool's height and orientation and straightens its elbow (the UR5's elbow
towards 0; the Panda's joint 4 towards about -0.47 rad, where its link offsets make the arm straight), the
other joints of its vertical plane following, all within the joint limits. The sweep value of an instance
is the smallest singular value of J_i (the two arms are mirror images, so it is the same for both), from
its value in the start posture (about 0.25 for the UR5, 0.2 for the Panda) down to ``sigma_end`` (1e-3)
in ``size`` geometric steps. ``extra`` records ``sigma_min1/2``, the manipulability sqrt(det J_i J_i^T)
``manipulability1/2``, the elbow angle ``elbow`` (rad) and the distance between the bases
``base_distance`` (m).

What physically happens at the end: each arm is almost fully stretched. J_i loses rank: the grasp can no
longer move outward along the arm, and a force along the stretched arm is carried by the links' structure
with almost no joint torque (J_i^T has a near-null direction). The squeeze between the arms (``squeeze``, a
null-space wrench along the grasp line) then hardly shows in the joint torques: the torques no longer pin it
down.

Which methods it stresses: those that choose the null-space wrench through the joint torques.
``gradient-projection[criterion=torque]`` minimises sum (tau / tau_max)^2, a cost that becomes flat along
the stretched direction, so the squeeze it settles on is ill-determined and grows along the sweep; the QP
methods' joint-torque rows become nearly dependent. Methods that never look at J (``s-inverse``, ``pinv``)
give the same f as in a relaxed posture, and their joint torques stay bounded. The UR5 is the default
because its straight elbow lies well inside its joint range and the effect is larger than on the Panda.
"""

from __future__ import annotations

from ..instance import ProblemError, ProblemSet

NAME = "arm-singularity"
DESCRIPTION = "bases moved apart until both elbows are nearly straight; sweep = sigma_min(J_i) down to 1e-3"
OPTIONS = {"robot": "ur5", "size": 40, "sigma_end": 1e-3}
DEFAULT = True


def count(robot: str, size: int, sigma_end: float) -> int:
    """The number of instances ``build`` makes: one per sweep value."""
    return size


def build(robot: str, size: int, sigma_end: float) -> ProblemSet:
    from ..arms import ROBOTS, stretch_problems  # Pinocchio and the robot models load only when built

    if robot not in ROBOTS:
        raise ProblemError(f"set {NAME!r}: option robot={robot!r} is unknown; the rule is one of {', '.join(ROBOTS)}")
    if size < 2:
        raise ProblemError(f"set {NAME!r}: option size={size!r} breaks the rule size >= 2")
    problems = stretch_problems(robot, size, sigma_end, NAME)
    meta = {"robot": robot, "sweep": "smallest singular value of J_i (equal for both arms)",
            "sweep_label": "sigma_min(J_i), J_i in SI (rows m/rad, 1)", "sweep_unit": None,
            "sweep_log": True,
            "swept": f"distance between the {robot} bases, until both elbows are nearly straight",
            "end": f"sigma_min(J_i) = {sigma_end:g}: J_i loses rank, a force along the stretched arm needs no joint torque",
            "stresses": ["gradient-projection[criterion=torque]", "qp-* joint-torque rows"],
            "sigma_start": problems[0].sweep, "sigma_end": problems[-1].sweep,
            "base_distance_m": [problems[0].extra["base_distance"].item(), problems[-1].extra["base_distance"].item()],
            "box_at_rest": True}
    return ProblemSet(NAME, problems, meta=meta)
