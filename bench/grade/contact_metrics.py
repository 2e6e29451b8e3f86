"""The contact metrics of a method's answers (DESIGN section 5), vectorised over a set.

Contact grasps (instances with ``contacts``; NaN / False on rigid grasps) are graded, always against the exact contact
model of ``problems.contact`` (Coulomb cone; for a patch Caron et al.'s centre-of-pressure and yaw
bounds), whatever a method enforces; components in each contact's frame (f_x, f_y, f_z = n . F_i, tau):

- ``viol_contact`` (N): the largest ``(|F_t| - mu f_z)+`` over the two contacts, the tangential force
  friction cannot supply (it includes pulling: f_z < 0);
- ``viol_contact_torque`` (N·m): the largest excess of a moment condition: ``|n_i|inf`` of a point
  contact, ``(|tau_x| - Y f_z)+``, ``(|tau_y| - X f_z)+`` (centre of pressure outside the patch) and
  ``(tau_z - tau_max)+``, ``(tau_min - tau_z)+`` (torsional slip) of a patch;
- ``friction_margin`` (N): the smallest ``mu f_z - |F_t|`` over the contacts, how much tangential force
  either contact could still take before it slips (< 0: it slips);
- ``slip``: a contact slips, translationally (``|F_t| > mu f_z``) or, on a patch, torsionally (tau_z outside
  [tau_min, tau_max]), beyond the tolerance 1e-6 + 1e-6 x mu f_z (N) or x mu (X + Y) f_z (N·m);
- ``normal_force`` (N): ``f_z,1 + f_z,2``, the total squeeze of the two hands;
- ``grip_ratio``: ``normal_force`` over the least total normal force with which the instance can be held
  under all its limits (the reference's ``grip_min``, exact cone);
- ``normal_excess`` (N): ``normal_force`` minus that of the exact-cone reference optimum (for a pyramid
  method: the normal force the pyramid costs).

``within_limits`` includes every contact condition (to 1e-6 + 1e-6 x its bound); a method with the
capability ``contacts`` is honest only within them. Its ``ref_*`` columns and the infeasibility verdicts
it is graded on are the exact reference's, or, for a method that enforces the inscribed pyramid
(``Method.contact_facets``) with the reference's number of facets, the pyramid reference's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ldbench import problems

COLUMNS: dict[str, str] = {
    "viol_contact": "float64", "viol_contact_torque": "float64", "friction_margin": "float64", "slip": "bool",
    "normal_force": "float64", "grip_ratio": "float64", "normal_excess": "float64",
}


def contact_facets(method: Any) -> int | None:
    """The facets of the pyramid a method with the capability ``contacts`` enforces (None: the exact cone,
    or no capability)."""
    if method is None or "contacts" not in (getattr(method, "capabilities", ()) or ()):
        return None
    try:
        facets = method.contact_facets()
    except Exception:  # noqa: BLE001 - a plugin's broken answer means "exact cone", the default
        return None
    return None if facets is None else int(facets)



def contact_conditions(pset: problems.ProblemSet, f: np.ndarray, abs_tol: float = 1e-6,
                       rel_tol: float = 1e-6) -> dict[str, np.ndarray]:
    """The contact columns (module docstring) and ``ok`` (every contact condition within ``abs_tol`` +
    ``rel_tol`` x its bound, the tolerance of ``within_limits``; True on rigid grasps), vectorised over the
    set: components in each contact's frame, then closed forms."""
    n = len(pset)
    nan = np.full(n, np.nan)
    out = {"viol_contact": nan.copy(), "viol_contact_torque": nan.copy(), "friction_margin": nan.copy(),
           "slip": np.zeros(n, dtype=bool), "normal_force": nan.copy(), "ok": np.ones(n, dtype=bool)}
    if not pset.has_contacts:
        return out
    c = pset.contact_arrays
    present = c["present"]
    frame, mu, half = c["frame"][present], c["mu"][present], c["half"][present]
    fp = f[present].reshape(-1, 2, 2, 3)  # instance, arm, (force, moment), xyz
    F = np.einsum("naij,naj->nai", frame, fp[:, :, 0])   # (f_x, f_y, f_z) per arm
    T = np.einsum("naij,naj->nai", frame, fp[:, :, 1])   # (tau_x, tau_y, tau_z)
    X, Y = half[..., 0], half[..., 1]
    fz, ft = F[..., 2], np.hypot(F[..., 0], F[..., 1])
    with np.errstate(invalid="ignore"):
        friction = ft - mu * fz
        tol_force = abs_tol + rel_tol * np.abs(mu * fz)
        point = (X == 0.0) & (Y == 0.0)
        # Caron et al. 2015, Proposition 2: centre of pressure and yaw-torque bounds of the rectangle
        tau_min = -mu * (X + Y) * fz + np.abs(Y * F[..., 0] - mu * T[..., 0]) + np.abs(X * F[..., 1] - mu * T[..., 1])
        tau_max = mu * (X + Y) * fz - np.abs(Y * F[..., 0] + mu * T[..., 0]) - np.abs(X * F[..., 1] + mu * T[..., 1])
        cop = np.maximum(np.abs(T[..., 0]) - Y * fz, np.abs(T[..., 1]) - X * fz)
        yaw = np.maximum(T[..., 2] - tau_max, tau_min - T[..., 2])
        moment = np.where(point, np.abs(T).max(axis=-1), np.maximum(np.maximum(cop, yaw), 0.0))
        tol_moment = abs_tol + rel_tol * np.abs(mu * (X + Y) * fz)
        translational = friction > tol_force
        torsional = ~point & (yaw > tol_moment)
        ok = ~translational & (moment <= tol_moment)
    finite = np.isfinite(fp).all(axis=(1, 2, 3))
    out["viol_contact"][present] = np.maximum(friction, 0.0).max(axis=1)
    out["viol_contact_torque"][present] = moment.max(axis=1)
    out["friction_margin"][present] = (-friction).min(axis=1)
    out["slip"][present] = (translational | torsional).any(axis=1) & finite
    out["normal_force"][present] = fz.sum(axis=1)
    out["ok"][present] = ok.all(axis=1) & finite
    return out


def graded_reference(reference, method: Any):
    """The reference a method is graded on: the pyramid's (``ReferenceArrays`` with ``pyramid_*``) for a
    method that enforces the inscribed pyramid with ``pyramid_facets`` sides, the exact one otherwise."""
    facets = contact_facets(method)
    if reference.pyramid_verdict is None or facets is None or facets != reference.pyramid_facets:
        return reference
    return dataclasses.replace(reference, verdict=reference.pyramid_verdict.astype(str), f=reference.pyramid_f,
                               cost=reference.pyramid_cost, pyramid_verdict=None, pyramid_f=None, pyramid_cost=None)


def reference_columns(pset: problems.ProblemSet, normal_force: np.ndarray, exact) -> dict[str, np.ndarray]:
    """``normal_excess`` and ``grip_ratio`` against the exact reference ``exact`` (``ReferenceArrays``)."""
    n = len(pset)
    out = {"normal_excess": np.full(n, np.nan), "grip_ratio": np.full(n, np.nan)}
    if pset.has_contacts:
        with np.errstate(invalid="ignore", divide="ignore"):
            ref_normal = contact_conditions(pset, exact.f)["normal_force"]
            out["normal_excess"] = np.where(exact.verdict == "optimal", normal_force - ref_normal, np.nan)
            if exact.grip_min is not None:
                out["grip_ratio"] = normal_force / exact.grip_min
    return out
