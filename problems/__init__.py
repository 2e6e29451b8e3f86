"""ldbench problems: the rigid-body model of the held object and the shared problem instances."""

from .contact import Contact
from .instance import Arms, LoadProblem, ProblemError, ProblemSet
from .rigid_body import (
    STANDARD_GRAVITY,
    grasp_matrix,
    grasp_matrix_inv,
    null_space,
    object_wrench,
    skew,
    stacked_grasp_matrix,
)
from .sets import SliceRecipe, available_sets, default_sets, get_set, get_slice, set_info, set_size, slice_recipes

__all__ = [
    "Arms", "Contact", "LoadProblem", "ProblemError", "ProblemSet", "STANDARD_GRAVITY", "SliceRecipe",
    "available_sets", "default_sets", "get_set", "get_slice", "grasp_matrix", "grasp_matrix_inv", "null_space",
    "object_wrench", "set_info", "set_size", "skew", "slice_recipes", "stacked_grasp_matrix",
]
