"""Contact grasps with friction: ``Contact``, how one hand touches the object.

Every other instance is a rigid grasp (each hand can push, pull and twist freely). A ``Contact`` says
instead that hand i only presses on the object at its grasp point p_i, so that the wrench
``f_i = [F_i; n_i]`` it exerts (the moment ``n_i`` taken about p_i) must lie in a friction cone:

- ``normal``: the unit vector (world axes) along which the hand pushes into the object;
- ``mu`` > 0: the Coulomb friction coefficient;
- ``half_x``, ``half_y``: half-sizes (m) of a rectangular flat contact patch centred at p_i; both 0 is a
  point contact, which transmits a force only;
- ``axis_x``: the patch's x axis, a unit vector orthogonal to ``normal`` (required for a patch; for a
  point contact it only orients the friction pyramid).

The contact frame (``Contact.frame``, rows) is ``t1 = axis_x``, ``t2 = normal x t1``, ``n = normal``
(right-handed: ``t1 x t2 = n``). A point contact without ``axis_x`` takes ``t1 = normalise(e x n)`` with
``e`` the world axis least aligned with n (the lowest index on ties), so the frame is deterministic. In
this frame the hand's wrench has the components

    f_x = t1 . F_i,  f_y = t2 . F_i,  f_z = n . F_i       (f_z >= 0: the hand pushes)
    tau_x = t1 . n_i, tau_y = t2 . n_i, tau_z = n . n_i

and the contact conditions (the suite's exact model) are:

- point contact: the Coulomb cone ``sqrt(f_x^2 + f_y^2) <= mu f_z`` (Kerr & Roth 1986; the friction-cone
  constraint of Boyd & Wegbreit 2007, Section II; Buss, Hashimoto & Moore 1996) and ``n_i = 0``;
- patch (X = half_x, Y = half_y): the contact wrench cone of the rectangle (Caron, Pham & Nakamura 2015,
  Proposition 2, the rows of ``U w <= 0``): (i) Coulomb friction on the resultant, here the exact cone
  ``sqrt(f_x^2 + f_y^2) <= mu f_z`` (rows 1-4 of U are its four-sided linearisation); (ii) the centre of
  pressure inside the patch, ``|tau_x| <= Y f_z``, ``|tau_y| <= X f_z`` (rows 5-8); (iii) torsional
  friction, ``tau_min <= tau_z <= tau_max`` (rows 9-16) with

      tau_min = -mu (X + Y) f_z + |Y f_x - mu tau_x| + |X f_y - mu tau_y|
      tau_max = +mu (X + Y) f_z - |Y f_x + mu tau_x| - |X f_y + mu tau_y|.

  Caron et al. derive (iii) from four-sided friction pyramids |f_x|, |f_y| <= mu f_z at the patch's
  vertices; it is exact for that model (tests/test_contacts.py checks it against the vertex LP), and it
  is the model used here for the torsional friction of a patch.

Solvers that take linear constraints only replace the cone by the friction pyramid with ``facets`` = m
sides inscribed in it: vertices at the angles ``2 pi k / m`` from t1 on the circle ``|F_t| = mu f_z``,
facets ``cos(phi_k) f_x + sin(phi_k) f_y <= mu cos(pi / m) f_z`` with ``phi_k = (2 k + 1) pi / m``.
Every force in the pyramid is in the cone; a tangential force midway between two vertices needs
``1 / cos(pi / m)`` times the normal force (8 facets: 8.2 % more) and one at a vertex the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
import numpy as np

from .errors import ProblemError

_UNIT_TOL = 1e-9        # |normal| and |axis_x| must be 1 to this, and axis_x . normal 0 to this
DEFAULT_FACETS = 8      # sides of the inscribed friction pyramid of the linear-only solvers
MIN_FACETS = 3


def _error(message: str) -> ProblemError:
    return ProblemError(message)


def _immutable(a: np.ndarray) -> np.ndarray:
    """A read-only float copy over an immutable buffer (numpy refuses ``setflags(write=True)``)."""
    a = np.asarray(a, dtype=float)
    return np.frombuffer(a.tobytes(order="C"), dtype=float).reshape(a.shape)


def _unit_vector(owner: str, name: str, value) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _error(f"{owner}.{name}: {value!r} is not numeric ({exc})") from None
    if a.shape != (3,):
        raise _error(f"{owner}.{name}: shape {a.shape} is wrong; the rule is shape (3,)")
    if not np.isfinite(a).all():
        raise _error(f"{owner}.{name}: {a.tolist()!r} breaks the rule finite values (no NaN or inf)")
    norm = float(np.linalg.norm(a))
    if abs(norm - 1.0) > _UNIT_TOL:
        raise _error(f"{owner}.{name}: {a.tolist()!r} has length {norm:.12g}; the rule is a unit vector "
                     f"(| |v| - 1 | <= {_UNIT_TOL:g})")
    return _immutable(a)


def _nonnegative(owner: str, name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise _error(f"{owner}.{name}: {value!r} is not a number") from None
    if not math.isfinite(v) or v < 0.0:
        raise _error(f"{owner}.{name}: {v!r} breaks the rule {name} >= 0 and finite (m)")
    return v


def default_tangent(normal: np.ndarray) -> np.ndarray:
    """``normalise(e x n)`` with e the world axis least aligned with n (lowest index on ties)."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(normal)))] = 1.0
    t = np.cross(e, normal)
    return t / np.linalg.norm(t)


@dataclass(frozen=True, eq=False)
class Contact:
    """How one hand touches the object (module docstring): ``normal`` (unit, world axes, the direction the
    hand pushes into the object), ``mu`` > 0, the half-sizes of a rectangular patch (0, 0: a point
    contact) and the patch's x axis ``axis_x`` (unit, orthogonal to normal; required for a patch).

    Invalid values raise ``ProblemError`` naming the field, the value and the rule; nothing is repaired
    (a normal of length 1.001 is an error, not normalised).
    """

    normal: np.ndarray
    mu: float
    half_x: float = 0.0
    half_y: float = 0.0
    axis_x: np.ndarray | None = None
    _frame: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        owner = "contact"
        set_ = object.__setattr__
        normal = _unit_vector(owner, "normal", self.normal)
        set_(self, "normal", normal)
        try:
            mu = float(self.mu)
        except (TypeError, ValueError):
            raise _error(f"{owner}.mu: {self.mu!r} is not a number") from None
        if not math.isfinite(mu) or mu <= 0.0:
            raise _error(f"{owner}.mu: {mu!r} breaks the rule mu > 0 and finite (friction coefficient)")
        set_(self, "mu", mu)
        set_(self, "half_x", _nonnegative(owner, "half_x", self.half_x))
        set_(self, "half_y", _nonnegative(owner, "half_y", self.half_y))
        axis = self.axis_x
        if axis is None:
            if not self.is_point:
                raise _error(f"{owner}.axis_x: None with half_x={self.half_x!r}, half_y={self.half_y!r}; the "
                             f"rule is an axis_x for a patch (half_x or half_y > 0)")
            t1 = default_tangent(normal)
        else:
            axis = _unit_vector(owner, "axis_x", axis)
            dot = float(axis @ normal)
            if abs(dot) > _UNIT_TOL:
                raise _error(f"{owner}.axis_x: {axis.tolist()!r} has axis_x . normal = {dot:.6g}; the rule is "
                             f"axis_x orthogonal to normal (|dot| <= {_UNIT_TOL:g})")
            t1 = axis
        set_(self, "axis_x", axis)
        frame = np.vstack([t1, np.cross(normal, t1), normal])
        set_(self, "_frame", _immutable(frame))

    @property
    def is_point(self) -> bool:
        return self.half_x == 0.0 and self.half_y == 0.0

    @property
    def frame(self) -> np.ndarray:
        """Rows ``t1, t2, n`` (3, 3): contact-frame components are ``frame @ v``."""
        return self._frame

    def rotated(self, R) -> "Contact":
        """The contact seen from a world frame rotated by R; ``axis_x`` becomes ``R t1``, so that the frame
        (and the friction pyramid of a point contact) turns with the world."""
        R = np.asarray(R, dtype=float)
        return Contact(R @ self.normal, self.mu, self.half_x, self.half_y, R @ self.frame[0])

    def scaled(self, length: float) -> "Contact":
        """The contact with lengths multiplied by ``length`` (the patch's half-sizes)."""
        return Contact(self.normal, self.mu, self.half_x * length, self.half_y * length, self.axis_x)

    def with_mu(self, mu: float) -> "Contact":
        return Contact(self.normal, mu, self.half_x, self.half_y, self.axis_x)

    def __repr__(self) -> str:
        kind = "point" if self.is_point else f"patch {2 * self.half_x:g} x {2 * self.half_y:g} m"
        return f"Contact(normal={self.normal.tolist()}, mu={self.mu:g}, {kind})"


def as_contacts(value) -> tuple[Contact, Contact] | None:
    """``LoadProblem.contacts``: None, or exactly two ``Contact`` (arm 1's, arm 2's)."""
    if value is None:
        return None
    try:
        items = tuple(value)
    except TypeError:
        raise _error(f"contacts: {value!r} breaks the rule: None or a pair (Contact, Contact)") from None
    if len(items) != 2:
        raise _error(f"contacts: {len(items)} items; the rule is exactly two, one Contact per arm")
    out = []
    for i, c in enumerate(items):
        if not isinstance(c, Contact):
            raise _error(f"contacts[{i}]: {type(c).__name__} is not a Contact")
        out.append(c)
    return out[0], out[1]


def pyramid_angles(facets: int) -> tuple[np.ndarray, float]:
    """Facet normal angles ``phi_k = (2 k + 1) pi / m`` and ``cos(pi / m)`` of the inscribed pyramid."""
    m = int(facets)
    if m < MIN_FACETS:
        raise _error(f"facets: {facets!r} breaks the rule facets >= {MIN_FACETS}")
    return (2.0 * np.arange(m) + 1.0) * math.pi / m, math.cos(math.pi / m)
