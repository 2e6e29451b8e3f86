"""``dual-ur5``: two Universal Robots UR5 arms lift and turn an 8 kg box.

The arms (example-robot-data's ``ur5``: 6 joints, effort limits 150/150/150/28/28/28 N·m) stand facing each
other, their bases 1.3 m apart along x and offset by -/+0.109 m in y so that their tool flanges meet the
box on the x axis (arm 2 is arm 1 turned by pi about the vertical through the box centre). They hold an
8 kg box of 0.5 x 0.3 x 0.2 m from above, each ``tool0`` frame at the centre of one end face (r_i = 0.25 m
at rest). Starting level with its CoM 0.25 m above the floor, the box follows the same lift and turn as in
``dual-panda`` (0.2 m up, 30 degrees about y, 2 s quintic), sampled at ``rate`` Hz (201 instances at the
default 100 Hz). No bounds on f; the joint-torque limits are the ones that matter.

Why 8 kg: more than one UR5's 5 kg rating, less than two; carrying the whole box alone, arm 1 needs 98 % of
a 28 N·m wrist limit (``s-inverse[c1=1]``) and arm 2 102 % (``s-inverse[c1=0]``), while the minimum-norm
split stays below 25 % on every joint. Option ``mass``
changes the box's mass (its size stays).
"""

from __future__ import annotations

from .lift import DURATION, sample_count

NAME = "dual-ur5"
DESCRIPTION = "two UR5s lift and turn an 8 kg box (0.2 m, 30 deg, 2 s), joint torques and 150/28 N·m limits"
OPTIONS = {"rate": 100.0, "mass": 8.0}
DEFAULT = True


def count(rate: float, mass: float) -> int:
    """The number of instances ``build`` makes (the samples of the trajectory), without building the arms."""
    return sample_count(rate, f"set {NAME!r}", DURATION)


def build(rate: float, mass: float):
    from ..arms import lift_turn_set  # Pinocchio and the robot models load only when the set is built

    return lift_turn_set("ur5", rate, NAME, mass)
