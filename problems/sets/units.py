"""``units``: the same physical instances written in SI and with lengths in millimetres.

What is swept: the length unit. Each physical instance appears twice with one shared ``name``: in SI
(``family`` "SI", ``extra["length_unit"]`` = 1.0) and with lengths in millimetres (``family`` "mm",
``extra["length_unit"]`` = 1e-3, the metres per length unit of the instance). ``sweep`` = the length unit
in metres. The physical instances are the three ``beam`` instances and the ``count`` instances of
``random`` with size ``count`` (which have per-arm force and wrist-torque bounds).

Writing an instance in a length unit of l metres (``express_in``), with mass in kg and time in s:
r_i, a and g are divided by l (mm, mm/s^2; gravity becomes (0, 0, -9810) mm/s^2), K by l^2 (kg mm^2),
angular quantities stay in rad/s and rad/s^2; the force unit is kg l / s^2 (mN) and the torque unit
kg l^2 / s^2 (mN mm), so force bounds are divided by l and torque bounds by l^2, and the weights of
the reference cost are multiplied by l^2 (forces) and l^4 (torques), so that 1/2 f^T diag(w) f is the
same number in both units. ``to_si`` maps an answer back: forces times l (mN -> N: x 1e-3), torques
times l^2 (mN mm -> N m: x 1e-6).

What happens at the end: nothing physical; the numbers change scale, the torque part of Y and of the
bounds by 1e6 and the force part by 1e3, and the reference weights by 1e-6 and 1e-12. A method whose
answer does not depend on the unit gives, mapped back, the SI answer to round-off.

Stresses: methods that add N and N·m in one norm (``pinv``, unweighted QPs) and solvers whose absolute
tolerances do not scale (QP solvers on the mm instances); the harness's invariance table.
"""

from __future__ import annotations

import numpy as np

from ..instance import LoadProblem, ProblemError, ProblemSet
from . import beam as beam_set
from . import random as random_set

NAME = "units"
DESCRIPTION = "beam and random instances written in SI and in millimetres (mN, mN·mm, kg·mm^2); invariance pairs"
OPTIONS = {"count": 8}
DEFAULT = True

LENGTH_UNITS = {"SI": 1.0, "mm": 1e-3}
_FORCE = np.array([True] * 3 + [False] * 3 + [True] * 3 + [False] * 3)


def _check_unit(length_unit: float) -> float:
    length_unit = float(length_unit)
    if not (np.isfinite(length_unit) and length_unit > 0):
        raise ProblemError(f"length_unit: {length_unit!r} breaks the rule length_unit > 0 (metres per unit)")
    return length_unit


def wrench_scale(length_unit: float) -> np.ndarray:
    """The (12,) factors that turn f = [F1; n1; F2; n2] in the unit system of ``length_unit`` into SI:
    l for the forces (kg l / s^2 -> N) and l^2 for the torques (kg l^2 / s^2 -> N m)."""
    length_unit = _check_unit(length_unit)
    return np.where(_FORCE, length_unit, length_unit * length_unit)


def to_si(f, length_unit) -> np.ndarray:
    """An answer ``f`` (..., 12) of an instance written with lengths in ``length_unit`` metres, in SI.

    ``length_unit`` is a scalar or one value per row of ``f`` (for example ``ps.extra_array("length_unit")``).
    For millimetres (1e-3): forces mN -> N (x 1e-3), torques mN·mm -> N·m (x 1e-6).
    """
    f = np.asarray(f, dtype=float)
    if f.shape[-1:] != (12,):
        raise ProblemError(f"f: shape {f.shape} is wrong; the rule is shape (..., 12)")
    units = np.asarray(length_unit, dtype=float)
    if not (np.isfinite(units).all() and (units > 0).all()):
        raise ProblemError(f"length_unit: {units!r} breaks the rule length_unit > 0 (metres per unit)")
    units = units[..., None]
    return f * np.where(_FORCE, units, units * units)


def express_in(p: LoadProblem, length_unit: float, **labels) -> LoadProblem:
    """The SI instance ``p`` written with lengths in ``length_unit`` metres (mass in kg, time in s).

    ``labels`` (set, name, family, sweep, extra) replace those of ``p``. Instances with arms are rejected:
    their Jacobians mix joint types whose units do not follow from a length unit alone.
    """
    length_unit = _check_unit(length_unit)
    if p.arms is not None:
        raise ProblemError(f"arms: instance {p.name!r} has arms; the rule is no arms (a length unit cannot be "
                           "applied to joint spaces)")
    scale = wrench_scale(length_unit)
    contacts = None if p.contacts is None else tuple(c.scaled(1.0 / length_unit) for c in p.contacts)
    return p.replace(
        contacts=contacts,
        inertia=p.inertia / (length_unit * length_unit),
        r1=p.r1 / length_unit, r2=p.r2 / length_unit,
        accel=p.accel / length_unit, gravity=p.gravity / length_unit,
        lower=p.lower / scale, upper=p.upper / scale, weights=p.weights * scale * scale,
        **labels,
    )


def length_units(ps: ProblemSet) -> np.ndarray | None:
    """Each instance's ``extra["length_unit"]`` (metres per unit), or None when every instance is in SI."""
    if not len(ps) or (ps.columns is not None and "length_unit" not in ps.columns["extra"]):
        return None
    if ps.columns is None and not all("length_unit" in p.extra for p in ps):
        return None
    units = ps.extra_array("length_unit").astype(float).reshape(len(ps))
    return None if (units == 1.0).all() else units


def in_si(ps: ProblemSet) -> ProblemSet:
    """The set with every instance written in another length unit converted back to SI (labels kept).

    The inverse of ``express_in``: an instance in ``length_unit`` metres is that unit's numbers read as SI
    and written in units of ``1 / length_unit``.
    """
    units = length_units(ps)
    if units is None:
        return ps
    problems = [p if u == 1.0 else express_in(p, 1.0 / u, extra={**p.extra, "length_unit": np.array(1.0)})
                for p, u in zip(ps, units)]
    return ProblemSet(ps.name, problems, ps.options, ps.meta)


def count(count: int) -> int:
    """The number of instances ``build(count)`` makes: the beam's variants and ``count`` random instances,
    each in every length unit."""
    return (len(beam_set.VARIANTS) + count) * len(LENGTH_UNITS)


def build(count: int) -> ProblemSet:
    if count < 0:
        raise ProblemError(f"set {NAME!r}: option count={count!r} breaks the rule count >= 0")
    physical = [q.replace(name=f"beam-{q.name}") for q in beam_set.build()]
    if count:
        physical += list(random_set.build(size=count))
    problems = []
    for q in physical:
        for family, unit in LENGTH_UNITS.items():
            problems.append(express_in(q, unit, set=NAME, name=q.name, family=family, sweep=unit,
                                       extra={"length_unit": np.array(unit)}))
    meta = {
        "sweep_label": "length unit (m)", "sweep_unit": "m", "sweep_log": True,
        "swept": "the same instances with lengths in m and in mm (forces mN, torques mN·mm, inertia kg·mm^2)",
        "end": "torque magnitudes x 1e6, force magnitudes x 1e3; map answers back with problems.sets.units.to_si",
        "stresses": ["pinv", "qp-* (unweighted or absolute tolerances)", "invariance table"],
        "length_units": dict(LENGTH_UNITS), "physical": {"beam": 3, "random": count},
    }
    return ProblemSet(NAME, problems, meta=meta)
