"""``dual-panda``: two Franka Emika Panda arms lift and turn a 3 kg box.

The arms (example-robot-data's ``panda``, finger joints locked 0.02 m open: 7 joints each, effort limits
87 N·m on joints 1-4 and 12 N·m on joints 5-7) stand 1.1 m apart on the world x axis, facing each other
(arm 2 is arm 1 turned by pi about the vertical through the box centre). They hold a 3 kg box of
0.4 x 0.2 x 0.15 m from above, each hand's TCP at the centre of one end face (r_i = 0.2 m along the box's
long axis at rest). Starting level with its CoM 0.3 m above the floor, the box rises 0.2 m and turns
30 degrees about the world y axis in 2 s (quintic minimum-jerk); arm 1's end rises 0.3 m, arm 2's 0.1 m.
Samples at ``rate`` Hz (t = 0 ... 2 s inclusive; 201 instances at the default 100 Hz) carry the joint
states, Jacobians, bias torques and torque limits (``problems.arms``); the instances have no bounds on f,
the limits that matter are the joint torques. The set's metadata records the smallest joint-limit margin
and smallest singular value of J_i along the trajectory, and the largest inverse-kinematics errors.

Why 3 kg: it is the Panda's rated payload, and it makes the 12 N·m wrist limits matter without making the
reference infeasible: carrying the whole box alone, arm 1 needs 91 % of a wrist limit (``s-inverse[c1=1]``)
and arm 2 111 % (``s-inverse[c1=0]``), while the minimum-norm split stays below 46 % on every joint. Option ``mass`` changes the box's mass
(its size stays): from about 11 kg on, even the minimum-norm split exceeds the wrist limit of arm 2 in part
of the motion and the torque limits bind in the reference (``mass=12``: at 8 of 21 samples at 10 Hz).
"""

from __future__ import annotations

from .lift import DURATION, sample_count

NAME = "dual-panda"
DESCRIPTION = "two Pandas lift and turn a 3 kg box (0.2 m, 30 deg, 2 s), joint torques and 12/87 N·m limits"
OPTIONS = {"rate": 100.0, "mass": 3.0}
DEFAULT = True


def count(rate: float, mass: float) -> int:
    """The number of instances ``build`` makes (the samples of the trajectory), without building the arms."""
    return sample_count(rate, f"set {NAME!r}", DURATION)


def build(rate: float, mass: float):
    from ..arms import lift_turn_set  # Pinocchio and the robot models load only when the set is built

    return lift_turn_set("panda", rate, NAME, mass)
