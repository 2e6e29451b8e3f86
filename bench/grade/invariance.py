"""Invariance checks (DESIGN section 5), per method on a deterministic sample of a set's instances.

Each check transforms an instance, solves it, maps the answer back and compares it with the answer to the
original instance:

- ``units``: lengths in mm instead of m. Lengths and accelerations x1000 (mm, mm/s^2), inertia x1e6
  (kg·mm^2), so forces come out in mN (x1000) and torques in mN·mm (x1e6); force and wrist-torque bounds,
  the linear rows of the Jacobians, the joint bias torques and the joint limits scale alike (joint torques
  are mN·mm). Weights are unchanged: that is the point, a cost that adds N^2 and (N·m)^2 depends on the
  length unit.
- ``exchange``: the two arms swapped (r1 <-> r2 and the halves of lower/upper/weights and of the arms);
  the answer is mapped back by swapping its halves.
- ``rotation``: the world frame rotated by the fixed rotation ``ROTATION`` (vectors R v, inertia R K R^T,
  Jacobians blockdiag(R, R) J). Box bounds on f are not rotation-invariant, so this check compares the
  original and the rotated instance both *with the box bounds removed* (joint-torque limits, which are
  invariant, are kept).

Contacts follow the instance: the patch half-sizes scale with the length unit, the two contacts swap
with the arms, normals and patch axes rotate with the world (``Contact.rotated`` carries the frame, so a
point contact's friction pyramid turns with it instead of being re-derived from the new world axes).

Per-instance ``extra`` inputs of methods follow the transformation where their meaning is known, so that
a method that reads them is compared on the same problem: ``M`` (6, 12), the map eps = M f, becomes
``M D^-1`` where f' = D f (D the unit scale, the swap of the arms, or the block rotation), so that eps is
unchanged; ``c1`` and ``virtual_mass_share``, arm 1's shares, become ``1 - c1`` when the arms are swapped; ``length_unit`` (metres
per length unit) is divided by 1000 with the unit; a commanded link load (``tension`` N, ``moment`` N·m at the
grasp line's midpoint, arm 2's) and a prescribed ``eps`` (a wrench at the CoM when no ``M`` is given) scale
with the units, rotate with the world, and the moment and eps change sign when the arms are swapped.
Other ``extra`` arrays are carried unchanged.
The m -> mm scaling of f is ``problems.sets.units.wrench_scale``; unlike ``units.express_in`` (which
multiplies the weights so that the reference cost is the same number in both units, and rejects
instances with arms) the weights stay as they are here and arms are transformed.
The difference is relative, force and torque parts apart: ``|F' - F|inf / s_F`` and ``|n' - n|inf / s_n``
with the scales ``s_F = max(|F|inf, |Y_F|inf, s_n' / l)``, ``s_n = max(|n|inf, |Y_n|inf, s_F' l)`` (primes:
the same maxima without the cross term, l the longer of |r1|, |r2|), the largest over the instances where
both answers are ``solved``.
"""

from __future__ import annotations

import math
import traceback

import numpy as np
import pandas as pd

from ldbench import problems
from ldbench.bench.grade.metrics import FORCE, TORQUE
from ldbench.problems import Arms, LoadProblem
from ldbench.problems.sets import units as units_set

CHECKS = ("units", "exchange", "rotation")
MM = 1000.0  # millimetres per metre
DEFAULT_SAMPLE = 8

COLUMNS: dict[str, str] = {
    "set": "str", "method": "str", "method_key": "str", "method_hash": "str", "check": "str",
    "n_sample": "int64", "n_compared": "int64", "n_status_changed": "int64",
    "max_rel_force": "float64", "max_rel_torque": "float64", "note": "str",
}

NOTES = {
    "units": "lengths m -> mm; forces mN, torques mN·mm; weights unchanged",
    "exchange": "arms 1 and 2 swapped",
    "rotation": "world frame rotated; box bounds removed from both instances (not rotation-invariant)",
}


def _axis_angle(axis, angle: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    K = problems.skew(k)
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)


ROTATION = _axis_angle([1.0, 2.0, 3.0], 0.7)


# --- the transformations ---------------------------------------------------------------------------------

def _scale_arms(arms: Arms | None, s: float) -> Arms | None:
    if arms is None:
        return None
    J1, J2 = np.array(arms.J1), np.array(arms.J2)
    J1[:3] *= s
    J2[:3] *= s
    return Arms(J1=J1, J2=J2, bias1=arms.bias1 * s * s, bias2=arms.bias2 * s * s,
                tau_max1=arms.tau_max1 * s * s, tau_max2=arms.tau_max2 * s * s,
                q=arms.q, qd=arms.qd, qdd=arms.qdd, scene=arms.scene)


def _wrench_scale(s: float) -> np.ndarray:
    """Factors that take f from SI to the unit with s length units per metre (force x s, torque x s^2)."""
    return 1.0 / units_set.wrench_scale(1.0 / s)


def _extra(p: LoadProblem, f_map: np.ndarray | None = None, swap: bool = False, unit: float = 1.0) -> dict:
    """``p.extra`` for the transformed instance (module docstring); ``f_map`` is D with f' = D f."""
    out = dict(p.extra)
    if f_map is not None and "M" in out and np.shape(out["M"]) == (6, 12):
        out["M"] = np.asarray(out["M"]) @ np.linalg.inv(f_map)
    for share in ("c1", "virtual_mass_share"):
        if swap and share in out and np.shape(out[share]) == ():
            out[share] = 1.0 - np.asarray(out[share])
    if unit != 1.0 and "length_unit" in out:
        out["length_unit"] = np.asarray(out["length_unit"]) / unit
    # A commanded internal load (``commanded-squeeze``): the link moment at the midpoint is arm 2's, so it
    # changes sign when the arms swap; the tension does not. eps (without a prescribed M) is a wrench at the
    # CoM, M f for the proposed M: it changes sign with the swap too (c1 <-> c2).
    if f_map is not None and unit != 1.0 and "tension" in out and np.shape(out["tension"]) == ():
        out["tension"] = np.asarray(out["tension"]) * f_map[0, 0]  # the force scale of the new unit
    if f_map is not None and "moment" in out and np.shape(out["moment"]) == (3,):
        out["moment"] = -np.asarray(out["moment"]) if swap else f_map[9:12, 9:12] @ np.asarray(out["moment"])
    if f_map is not None and "eps" in out and "M" not in out and np.shape(out["eps"]) == (6,):
        out["eps"] = -np.asarray(out["eps"]) if swap else f_map[6:12, 6:12] @ np.asarray(out["eps"])
    return out


def _swap_matrix() -> np.ndarray:
    P = np.zeros((12, 12))
    P[np.arange(12), np.r_[6:12, 0:6]] = 1.0
    return P


def to_millimetres(p: LoadProblem) -> LoadProblem:
    """The same instance with mm as the length unit."""
    s = MM
    k = _wrench_scale(s)
    contacts = None if p.contacts is None else tuple(c.scaled(s) for c in p.contacts)
    return p.replace(inertia=p.inertia * s * s, r1=p.r1 * s, r2=p.r2 * s, accel=p.accel * s,
                     gravity=p.gravity * s, lower=p.lower * k, upper=p.upper * k, arms=_scale_arms(p.arms, s),
                     extra=_extra(p, np.diag(k), unit=s), contacts=contacts)


def from_millimetres(f: np.ndarray) -> np.ndarray:
    """An answer of ``to_millimetres(p)`` in SI."""
    return units_set.to_si(f, 1.0 / MM)


def _swap(v: np.ndarray) -> np.ndarray:
    return np.concatenate([v[6:], v[:6]])


def _swap_states(arms: Arms, name: str):
    v = getattr(arms, name)
    if v is None:
        return None
    n1 = arms.dofs[0]
    return np.concatenate([v[n1:], v[:n1]])


def exchange_arms(p: LoadProblem) -> LoadProblem:
    """The same instance with the two arms' roles swapped."""
    arms = p.arms
    if arms is not None:
        arms = Arms(J1=arms.J2, J2=arms.J1, bias1=arms.bias2, bias2=arms.bias1, tau_max1=arms.tau_max2,
                    tau_max2=arms.tau_max1, q=_swap_states(arms, "q"), qd=_swap_states(arms, "qd"),
                    qdd=_swap_states(arms, "qdd"), scene=arms.scene)
    contacts = None if p.contacts is None else p.contacts[::-1]
    return p.replace(r1=p.r2, r2=p.r1, lower=_swap(p.lower), upper=_swap(p.upper), weights=_swap(p.weights),
                     arms=arms, extra=_extra(p, _swap_matrix(), swap=True), contacts=contacts)


def exchanged_back(f: np.ndarray) -> np.ndarray:
    return _swap(np.asarray(f, dtype=float))


def without_box_bounds(p: LoadProblem) -> LoadProblem:
    return p.replace(lower=None, upper=None)


def _block_rotation(R: np.ndarray) -> np.ndarray:
    B = np.zeros((12, 12))
    for k in range(4):
        B[3 * k:3 * k + 3, 3 * k:3 * k + 3] = R
    return B


def rotate_world(p: LoadProblem, R: np.ndarray = ROTATION) -> LoadProblem:
    """The instance (without box bounds) seen from a world frame rotated by R."""
    K = R @ p.inertia @ R.T
    arms = p.arms
    if arms is not None:
        B = _block_rotation(R)[:6, :6]
        arms = Arms(J1=B @ arms.J1, J2=B @ arms.J2, bias1=arms.bias1, bias2=arms.bias2, tau_max1=arms.tau_max1,
                    tau_max2=arms.tau_max2, q=arms.q, qd=arms.qd, qdd=arms.qdd, scene=arms.scene)
    contacts = None if p.contacts is None else tuple(c.rotated(R) for c in p.contacts)
    return p.replace(inertia=(K + K.T) / 2, r1=R @ p.r1, r2=R @ p.r2, accel=R @ p.accel, omega=R @ p.omega,
                     alpha=R @ p.alpha, gravity=R @ p.gravity, lower=None, upper=None, arms=arms,
                     extra=_extra(p, _block_rotation(R)), contacts=contacts)


def rotated_back(f: np.ndarray, R: np.ndarray = ROTATION) -> np.ndarray:
    return _block_rotation(R).T @ np.asarray(f, dtype=float)


# --- the checks ------------------------------------------------------------------------------------------

def sample_indices(n: int, sample: int) -> np.ndarray:
    """Up to ``sample`` evenly spaced indices of a set of size n (deterministic)."""
    if n == 0 or sample < 1:
        return np.zeros(0, dtype=int)
    return np.unique(np.linspace(0, n - 1, min(sample, n)).round().astype(int))


def _solve(method, p: LoadProblem, solve=None):
    """(f, solved?) with ``reset`` first: every instance is solved on its own here. ``solve(method, p)``
    replaces ``method.solve(p)`` (the runner passes one that enforces its time limit)."""
    method.reset()
    try:
        sol = method.solve(p) if solve is None else solve(method, p)
    except Exception:  # noqa: BLE001 - a raising method compares as "not solved"
        return np.full(12, np.nan), False
    f = np.asarray(sol.f, dtype=float)
    ok = sol.status == "solved" and f.shape == (12,) and bool(np.isfinite(f).all())
    return (f if f.shape == (12,) else np.full(12, np.nan)), ok


def _relative(f_ref: np.ndarray, f_back: np.ndarray, p: LoadProblem) -> tuple[float, float]:
    d = np.abs(f_back - f_ref)
    force, torque = _scales(f_ref, p)
    return float(d[FORCE].max()) / force, float(d[TORQUE].max()) / torque


def _scales(f: np.ndarray, p: LoadProblem) -> tuple[float, float]:
    """The force and torque scales of an instance and its answer: the largest force (N) and torque (N·m)
    components, each also converted from the other through the longer lever arm, so that neither scale is
    zero when its own part happens to vanish (e.g. the torques of a static beam)."""
    arm = max(float(np.linalg.norm(p.r1)), float(np.linalg.norm(p.r2)), 1e-12)
    force = max(float(np.abs(f[FORCE]).max()), float(np.abs(p.Y[:3]).max()))
    torque = max(float(np.abs(f[TORQUE]).max()), float(np.abs(p.Y[3:]).max()))
    return max(force, torque / arm, 1e-300), max(torque, force * arm, 1e-300)


_TRANSFORMS = {
    "units": (lambda p: p, to_millimetres, from_millimetres),
    "exchange": (lambda p: p, exchange_arms, exchanged_back),
    "rotation": (without_box_bounds, rotate_world, rotated_back),
}


def failed_rows(set_name: str, method_name: str, method_key: str, method_hash: str, note: str) -> pd.DataFrame:
    """The rows of a check that could not be completed (NaN differences, the reason in ``note``)."""
    rows = [{"set": set_name, "method": method_name.partition("[")[0], "method_key": method_key,
             "method_hash": method_hash, "check": check, "n_sample": 0, "n_compared": 0, "n_status_changed": 0,
             "max_rel_force": math.nan, "max_rel_torque": math.nan, "note": note} for check in CHECKS]
    return pd.DataFrame(rows, columns=list(COLUMNS)).astype({k: v for k, v in COLUMNS.items() if v != "str"})


def check_method(method, pset: problems.ProblemSet, indices=None, sample: int = DEFAULT_SAMPLE,
                 method_hash: str = "", solve=None) -> pd.DataFrame:
    """One row per check of ``CHECKS`` for ``method`` on the sampled instances of ``pset``; ``solve`` as in
    ``_solve``."""
    if indices is None:
        indices = sample_indices(len(pset), sample)
    rows = []
    for check in CHECKS:
        original, transform, back = _TRANSFORMS[check]
        rel_force, rel_torque, compared, changed, notes = [], [], 0, 0, [NOTES[check]]
        for i in indices:
            p = pset[int(i)]
            try:
                p0, p1 = original(p), transform(p)
            except problems.ProblemError as exc:
                notes.append(f"instance {int(i)}: transform rejected ({exc})")
                continue
            except Exception:  # noqa: BLE001
                notes.append(f"instance {int(i)}: {traceback.format_exc(limit=1).strip()}")
                continue
            f0, ok0 = _solve(method, p0, solve)
            f1, ok1 = _solve(method, p1, solve)
            if ok0 != ok1:
                changed += 1
            if ok0 and ok1:
                a, b = _relative(f0, back(f1), p0)
                rel_force.append(a)
                rel_torque.append(b)
                compared += 1
        method.reset()
        rows.append({
            "set": pset.name, "method": method.name, "method_key": method.key, "method_hash": method_hash,
            "check": check, "n_sample": len(indices), "n_compared": compared, "n_status_changed": changed,
            "max_rel_force": max(rel_force) if rel_force else math.nan,
            "max_rel_torque": max(rel_torque) if rel_torque else math.nan,
            "note": "; ".join(notes),
        })
    return pd.DataFrame(rows, columns=list(COLUMNS)).astype({k: v for k, v in COLUMNS.items() if v != "str"})
