"""``dual-panda-heavy``: the ``dual-panda`` scene with a 12 kg box, where the joint-torque limits bind.

The same two Pandas, box size and lift-and-turn motion as ``dual-panda`` (see that module), but the box
weighs 12 kg, four times the Panda's rated payload. From about 11 kg on even the minimum-norm split
exceeds the 12 N·m wrist limits of arm 2 in part of the motion, so the reference optimum has active
joint-torque limits: this is the set on which the QP methods' torque rows (and ``s-inverse-qp``'s)
matter, and on which methods that ignore the arms (``s-inverse``, ``pinv``) violate joint limits.
"""

from __future__ import annotations

from .lift import DURATION, sample_count

NAME = "dual-panda-heavy"
DESCRIPTION = "dual-panda with a 12 kg box: the joint-torque limits bind in the reference optimum"
OPTIONS = {"rate": 50.0, "mass": 12.0}
DEFAULT = True


def count(rate: float, mass: float) -> int:
    """The number of instances ``build`` makes (the samples of the trajectory), without building the arms."""
    return sample_count(rate, f"set {NAME!r}", DURATION)


def build(rate: float, mass: float):
    from ..arms import lift_turn_set  # Pinocchio and the robot models load only when the set is built

    return lift_turn_set("panda", rate, NAME, mass)
