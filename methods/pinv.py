"""``pinv`` and ``pinv-weighted``: minimum-norm solutions of ``L f = Y``.

``pinv`` is the Moore-Penrose solution ``f = L^T (L L^T)^-1 Y`` (ref. [2] of the paper), computed in closed
form without an SVD or a linear solve. With ``s = r1 + r2`` and ``d = r1 - r2``, the Schur complement of the
force block of ``L L^T = [[2I, skew(s)], [-skew(s), 2I - skew(r1)^2 - skew(r2)^2]]`` is
``C = (2 + |d|^2/2) I - d d^T / 2``, whose inverse (Sherman-Morrison) is ``(I + d d^T / 4) / (2 + |d|^2/2)``.
Hence for a wrench w = [w_F; w_n]:

    y = C^-1 (w_n + s x w_F / 2),   x = (w_F - s x y) / 2,   f_i = [x + r_i x y; y].

``pinv-weighted`` minimises ``f^T W f`` instead: ``f = W^-1 L^T (L W^-1 L^T)^-1 Y`` with ``weights`` as in
``methods.weights`` (``"instance"``: the problem's weights, ``"ones"``, ``"length"``: torque components
weighted 1/l^2 with l = ``length`` so that the norm does not depend on the length unit, or a (12,) array).
"""

from __future__ import annotations

import numpy as np

from .base import BatchSolution, Method, Solution
from .weights import check_weights, resolve_weights, resolve_weights_batch

_SOLVED = "solved"


def min_norm(r1, r2, w) -> list[float]:
    """``L^T (L L^T)^-1 w`` for one instance: r1, r2 (3 floats), w (6 floats); returns 12 floats."""
    x1, y1, z1 = r1
    x2, y2, z2 = r2
    a, b, c, d, e, g = w
    sx, sy, sz = x1 + x2, y1 + y2, z1 + z2
    dx, dy, dz = x1 - x2, y1 - y2, z1 - z2
    ux = d + 0.5 * (sy * c - sz * b)
    uy = e + 0.5 * (sz * a - sx * c)
    uz = g + 0.5 * (sx * b - sy * a)
    k = 1.0 / (2.0 + 0.5 * (dx * dx + dy * dy + dz * dz))
    du = 0.25 * (dx * ux + dy * uy + dz * uz)
    yx, yy, yz = k * (ux + dx * du), k * (uy + dy * du), k * (uz + dz * du)
    xx = 0.5 * (a - (sy * yz - sz * yy))
    xy = 0.5 * (b - (sz * yx - sx * yz))
    xz = 0.5 * (c - (sx * yy - sy * yx))
    # Same operation order as min_norm_batch, so that both give bit-identical answers.
    return [xx + (y1 * yz - z1 * yy), xy + (z1 * yx - x1 * yz), xz + (x1 * yy - y1 * yx), yx, yy, yz,
            xx + (y2 * yz - z2 * yy), xy + (z2 * yx - x2 * yz), xz + (x2 * yy - y2 * yx), yx, yy, yz]


def min_norm_batch(r1, r2, w) -> np.ndarray:
    """``L^T (L L^T)^-1 w`` over a set: r1, r2 (n, 3), w (n, 6); returns (n, 12). Same formulas, row layout."""
    x1, y1, z1 = r1.T
    x2, y2, z2 = r2.T
    a, b, c, d, e, g = w.T
    sx, sy, sz = x1 + x2, y1 + y2, z1 + z2
    dx, dy, dz = x1 - x2, y1 - y2, z1 - z2
    ux = d + 0.5 * (sy * c - sz * b)
    uy = e + 0.5 * (sz * a - sx * c)
    uz = g + 0.5 * (sx * b - sy * a)
    k = 1.0 / (2.0 + 0.5 * (dx * dx + dy * dy + dz * dz))
    du = 0.25 * (dx * ux + dy * uy + dz * uz)
    fT = np.empty((12, w.shape[0]))
    yx, yy, yz = fT[3], fT[4], fT[5]
    np.multiply(k, ux + dx * du, out=yx)
    np.multiply(k, uy + dy * du, out=yy)
    np.multiply(k, uz + dz * du, out=yz)
    fT[9:12] = fT[3:6]
    xx = 0.5 * (a - (sy * yz - sz * yy))
    xy = 0.5 * (b - (sz * yx - sx * yz))
    xz = 0.5 * (c - (sx * yy - sy * yx))
    fT[0] = xx + (y1 * yz - z1 * yy)
    fT[1] = xy + (z1 * yx - x1 * yz)
    fT[2] = xz + (x1 * yy - y1 * yx)
    fT[6] = xx + (y2 * yz - z2 * yy)
    fT[7] = xy + (z2 * yx - x2 * yz)
    fT[8] = xz + (x2 * yy - y2 * yx)
    return fT.T


class Pinv(Method):
    name = "pinv"
    summary = "Moore-Penrose minimum-norm f = L^T (L L^T)^-1 Y, in closed form"
    capabilities = frozenset({"batch"})

    def solve(self, p) -> Solution:
        return Solution(np.array(min_norm(p.r1.tolist(), p.r2.tolist(), p.Y.tolist())), _SOLVED)

    def solve_batch(self, ps) -> BatchSolution:
        if len(ps) == 0:
            return BatchSolution(np.zeros((0, 12)), np.zeros(0, dtype=object))
        return BatchSolution(min_norm_batch(ps.r1, ps.r2, ps.Y), _SOLVED)


def weighted_min_norm(L: np.ndarray, winv: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``W^-1 L^T (L W^-1 L^T)^-1 Y`` for L (..., 6, 12), winv = 1/w (..., 12), Y (..., 6)."""
    LW = L * winv[..., None, :]
    A = LW @ np.swapaxes(L, -1, -2)
    x = np.linalg.solve(A, Y[..., None])
    return (np.swapaxes(LW, -1, -2) @ x)[..., 0]


class PinvWeighted(Method):
    name = "pinv-weighted"
    summary = "weighted minimum-norm f = W^-1 L^T (L W^-1 L^T)^-1 Y (weights: instance, ones, length or (12,))"
    parameters = {"weights": "instance", "length": 1.0}
    parameter_types = {"weights": (str, np.ndarray)}
    capabilities = frozenset({"weights", "batch"})

    def check_parameters(self) -> None:
        check_weights(self.name, self.params["weights"], self.params["length"])
        w = self.params["weights"]
        self._winv = None if isinstance(w, str) and w == "instance" else 1.0 / resolve_weights(w, self.params["length"], None)

    def solve(self, p) -> Solution:
        winv = 1.0 / p.weights if self._winv is None else self._winv
        return Solution(weighted_min_norm(p.L, winv, p.Y), _SOLVED)

    def solve_batch(self, ps) -> BatchSolution:
        if len(ps) == 0:
            return BatchSolution(np.zeros((0, 12)), np.zeros(0, dtype=object))
        winv = 1.0 / resolve_weights_batch(self.params["weights"], self.params["length"], ps)
        return BatchSolution(weighted_min_norm(ps.L, winv, ps.Y), _SOLVED)


METHODS = [Pinv, PinvWeighted]
