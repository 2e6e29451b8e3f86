"""The weight vector of a weighted minimum-norm cost ``1/2 f^T diag(w) f``, shared by every weighted method.

``weights`` is ``"instance"`` (the problem's own weights, the reference cost), ``"ones"`` (Euclidean),
``"length"`` (forces weighted 1, torques 1/l^2 with l = ``length`` in metres, so that the norm adds
N^2 to (N·m / m)^2 and does not depend on the length unit), or an explicit (12,) array of positive numbers.
"""

from __future__ import annotations

import numpy as np

from .base import MethodError

WEIGHT_CHOICES = ("instance", "ones", "length")


def check_weights(owner: str, weights, length: float) -> None:
    """Raise ``MethodError`` for a weight specification that breaks the rules above."""
    if isinstance(weights, str):
        if weights not in WEIGHT_CHOICES:
            raise MethodError(f"{owner}: parameter weights={weights!r} is unknown; accepted: "
                              f"{', '.join(WEIGHT_CHOICES)} or a (12,) array of positive numbers")
    else:
        w = np.asarray(weights, dtype=float)
        if w.shape != (12,) or not np.isfinite(w).all() or (w <= 0).any():
            raise MethodError(f"{owner}: parameter weights has shape {w.shape} or non-positive entries; "
                              f"the rule is a (12,) array of finite numbers > 0")
    if not (np.isfinite(length) and length > 0):
        raise MethodError(f"{owner}: parameter length={length!r} breaks the rule length > 0 (m)")


def length_weights(length: float) -> np.ndarray:
    t = 1.0 / length**2
    return np.array([1, 1, 1, t, t, t, 1, 1, 1, t, t, t], dtype=float)


def resolve_weights(weights, length: float, p) -> np.ndarray:
    """The (12,) weights for problem ``p``."""
    if isinstance(weights, str):
        if weights == "instance":
            return np.array(p.weights)
        if weights == "ones":
            return np.ones(12)
        return length_weights(length)
    return np.asarray(weights, dtype=float)


def resolve_weights_batch(weights, length: float, ps) -> np.ndarray:
    """The (n, 12) weights for every problem of the ``ProblemSet`` ``ps``."""
    if isinstance(weights, str) and weights == "instance":
        return np.array(ps.weights)
    return np.broadcast_to(resolve_weights(weights, length, None), (len(ps), 12)).copy()
