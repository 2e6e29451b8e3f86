"""The certified reference optimum of every instance of a problem set (DESIGN section 5).

For an instance with limits the reference is ``argmin 1/2 f^T diag(w) f`` subject to ``L f = Y``, the
force/wrist-torque bounds and (with arms) the joint-torque limits ``-tau_max_i <= bias_i + J_i^T f_i <=
tau_max_i``, with the instance's own weights. It is solved by two independent exact dual active-set
solvers, DAQP and quadprog (Goldfarb-Idnani); each answer must pass ``check_kkt`` and the two must agree.
Infeasibility is certified only when both solvers report it and a phase-one LP (HiGHS) finds a least
scaled violation above ``INFEASIBLE_MARGIN``. Anything else is ``flagged`` and left out of the ``ref_*``
metrics. Instances without limits get the closed-form weighted minimum-norm solution.

The constraint rows are built from the instance itself (``certificate``), not with the QP methods' code, so
that a mistake in the methods' formulation shows up as a disagreement instead of being graded as correct.

Contact grasps (instances with ``contacts``) have two references. The exact one keeps the friction cones
as second-order cones: an SOCP solved by clarabel and SCS and certified by the KKT conditions
(``contact_reference``); ``f``, ``cost`` and ``verdict`` are that one's. The pyramid one replaces each cone
by its inscribed pyramid with ``PYRAMID_FACETS`` sides and is solved and certified like any QP above
(``pyramid_f``, ``pyramid_cost``, ``pyramid_verdict``); methods that enforce that pyramid are graded on it.
quadprog can cycle on the degenerate vertices of these QPs, so it runs in a child process with a time
limit there; where it gives no answer, DAQP's answer stands if it passes the KKT certificate (``note``).
``grip_min`` is the least total normal force that holds the object (exact cones). On rigid grasps the
pyramid fields repeat the exact ones and ``grip_min`` is NaN.

``get_reference(pset)`` caches the result on disk, keyed by the set's name, options, a hash of the
instance data and ``CODE_VERSION``; the cache lives in ``$LDBENCH_CACHE/reference`` (or
``$XDG_CACHE_HOME/ldbench/reference``, default ``~/.cache/ldbench/reference``).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from ldbench import problems
from ldbench.problems.contact import DEFAULT_FACETS

from . import contact_reference
from .certificate import (  # noqa: F401 - the certificate's names are part of this module's interface
    ACTIVE_TOL, AGREE_TOL, APEX_DIRECTIONS, CANDIDATE_TOL, COMPLEMENTARITY_TOL, INFEASIBLE_MARGIN, KKT,
    PRIMAL_TOL, STATIONARITY_TOL, Rows, _kkt, _solve_daqp, _solve_quadprog, check_kkt, contact_rows, limit_rows,
    phase_one, solve_quadprog_guarded,
)

# Bump when anything that changes the stored numbers changes.
CODE_VERSION = "4"
VERDICTS = ("optimal", "infeasible", "flagged")
PYRAMID_FACETS = DEFAULT_FACETS  # sides of the pyramid reference (the methods' default)

def weighted_min_norm(w: np.ndarray, L: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``W^-1 L^T (L W^-1 L^T)^-1 Y``, the optimum without limits.

    Computed as the minimum-norm least-squares solution of ``(L W^-1/2) x = Y`` (SVD, not the normal
    equations, whose condition number is cond(L)^2: about 1e8 for the 100 m lever arms) with one step of
    iterative refinement, then ``f = W^-1/2 x``.
    """
    s = 1.0 / np.sqrt(w)
    A = L * s
    x = np.linalg.lstsq(A, Y, rcond=None)[0]
    x = x + np.linalg.lstsq(A, Y - A @ x, rcond=None)[0]
    return s * x


# ----------------------------------------------------------------------------------------------------
# The reference of a set

@dataclass
class Reference:
    """Per-instance reference data of a set (arrays of length n).

    ``verdict`` is "optimal", "infeasible" or "flagged"; ``f`` (n, 12) and ``cost`` are NaN unless optimal;
    ``active`` says some limit is active at the optimum, ``active_bounds`` (n, 12) which bounds on f are,
    ``active_joint`` whether a joint-torque limit is; ``primal``, ``stationarity``, ``complementarity``
    are the KKT residuals of ``f``; ``solver_gap`` the scaled distance between the two solvers' answers;
    ``margin`` the phase-one least scaled violation (NaN where it was not needed); ``note`` says why an
    instance was flagged. On contact grasps (module docstring) these describe the exact conic reference,
    ``active_contact`` says a contact condition is active at its optimum, and ``pyramid_verdict``,
    ``pyramid_f``, ``pyramid_cost``, ``pyramid_note`` describe the reference of the inscribed pyramid with
    ``pyramid_facets`` sides; ``grip_min`` is the least total normal force (N).
    """

    set_name: str
    key: str
    verdict: np.ndarray
    f: np.ndarray
    cost: np.ndarray
    active: np.ndarray
    active_bounds: np.ndarray
    active_joint: np.ndarray
    primal: np.ndarray
    stationarity: np.ndarray
    complementarity: np.ndarray
    solver_gap: np.ndarray
    margin: np.ndarray
    note: np.ndarray
    active_contact: np.ndarray
    pyramid_verdict: np.ndarray
    pyramid_f: np.ndarray
    pyramid_cost: np.ndarray
    pyramid_note: np.ndarray
    grip_min: np.ndarray
    pyramid_facets: int = PYRAMID_FACETS

    def __len__(self) -> int:
        return len(self.verdict)

    @property
    def optimal(self) -> np.ndarray:
        return self.verdict == "optimal"

    @property
    def infeasible(self) -> np.ndarray:
        return self.verdict == "infeasible"

    @property
    def flagged(self) -> np.ndarray:
        return self.verdict == "flagged"

    def fractions(self) -> dict[str, float]:
        """Fractions of all instances that are optimal with an active limit, infeasible, flagged."""
        n = max(len(self), 1)
        return {"active": float((self.optimal & self.active).sum() / n),
                "infeasible": float(self.infeasible.sum() / n),
                "flagged": float(self.flagged.sum() / n)}

    def save(self, path) -> Path:
        """Write to ``path`` (.npz, no pickle) atomically: a temporary file in the same directory, then rename."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
        for name in ("verdict", "note", "pyramid_verdict", "pyramid_note"):
            arrays[name] = arrays[name].astype(str)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    @classmethod
    def load(cls, path) -> "Reference":
        """Read a file written by ``save``; ``ValueError`` naming what is wrong if it is damaged."""
        try:
            with np.load(path, allow_pickle=False) as data:
                values = {f.name: data[f.name] for f in fields(cls)}
        except Exception as exc:  # noqa: BLE001 - zipfile, zlib, EOF, numpy and key errors of a damaged file
            raise ValueError(f"{type(exc).__name__}: {exc}") from None
        n = values["verdict"].shape[0] if values["verdict"].ndim == 1 else -1
        shapes = {"f": (n, 12), "cost": (n,), "active_bounds": (n, 12)}
        bad = [k for k, shape in shapes.items() if values[k].shape != shape]
        if n < 0 or bad or not set(values["verdict"].astype(str)) <= set(VERDICTS):
            raise ValueError(f"inconsistent arrays ({', '.join(bad) or 'verdict'})")
        values["set_name"] = str(values["set_name"])
        values["key"] = str(values["key"])
        values["pyramid_facets"] = int(values["pyramid_facets"])
        return cls(**values)


def _solve_one(p: problems.LoadProblem, L: np.ndarray, Y: np.ndarray) -> dict:
    """The reference of one instance; ``L``, ``Y`` are p's (passed in from the set's stacked arrays)."""
    w = np.asarray(p.weights)
    if p.contacts is None:
        out = _solve_linear(p, w, L, Y, limit_rows(p))
        out.update(pyramid_verdict=out["verdict"], pyramid_f=out["f"], pyramid_note=out["note"], grip_min=np.nan,
                   active_contact=False)
        return out
    out = contact_reference.solve_exact(p, w, L, Y, limit_rows(p))
    pyramid = _solve_linear(p, w, L, Y, limit_rows(p, facets=PYRAMID_FACETS), PYRAMID_FACETS)
    out.update(pyramid_verdict=pyramid["verdict"], pyramid_f=pyramid["f"], pyramid_note=pyramid["note"])
    return out


def _solve_linear(p: problems.LoadProblem, w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows,
                  facets: int | None = None) -> dict:
    """The QP reference (module docstring) over the linear ``rows`` (no cones)."""
    out = {"verdict": "flagged", "f": np.full(12, np.nan), "primal": np.nan, "stationarity": np.nan,
           "complementarity": np.nan, "solver_gap": np.nan, "margin": np.nan, "note": "",
           "active_bounds": np.zeros(12, bool), "active_joint": False}
    if not rows.limited.any():
        f = weighted_min_norm(w, L, Y)
        kkt = _kkt(w, L, Y, rows, f)
        out.update(verdict="optimal" if kkt.ok else "flagged", f=f, primal=kkt.primal,
                   stationarity=kkt.stationarity, complementarity=kkt.complementarity, solver_gap=0.0,
                   note="" if kkt.ok else f"closed form fails KKT: {kkt.failures()}")
        return out
    status_a, fa = _solve_daqp(w, L, Y, rows)
    status_b, fb = (_solve_quadprog if facets is None else solve_quadprog_guarded)(w, L, Y, rows)
    if fa is not None and fb is not None:
        ka, kb = _kkt(w, L, Y, rows, fa), _kkt(w, L, Y, rows, fb)
        gap = float(np.abs(fa - fb).max() / max(np.abs(fa).max(), np.finfo(float).tiny))
        out.update(f=fa, primal=ka.primal, stationarity=ka.stationarity, complementarity=ka.complementarity,
                   solver_gap=gap)
        problems_found = [f"daqp: {ka.failures()}" if not ka.ok else "",
                          f"quadprog: {kb.failures()}" if not kb.ok else "",
                          f"solvers disagree by {gap:.3g}" if gap > AGREE_TOL else ""]
        note = "; ".join(s for s in problems_found if s)
        if note:
            out.update(f=np.full(12, np.nan), note=note)
            return out
        active = ka.active_lower | ka.active_upper
        out.update(verdict="optimal", active_bounds=active[:12], active_joint=bool(active[12:].any()))
        return out
    if status_a == "infeasible" and status_b == "infeasible":
        margin = phase_one(p, facets=facets)
        out["margin"] = margin
        if margin > INFEASIBLE_MARGIN:
            out["verdict"] = "infeasible"
        else:
            out["note"] = f"both solvers report infeasible but the phase-one LP gives {margin:.3g}"
        return out
    if fa is not None and status_b.startswith("quadprog: no answer"):
        ka = _kkt(w, L, Y, rows, fa)  # quadprog cycled: DAQP's answer stands if the certificate passes
        if ka.ok:
            active = ka.active_lower | ka.active_upper
            out.update(verdict="optimal", f=fa, primal=ka.primal, stationarity=ka.stationarity,
                       complementarity=ka.complementarity, active_bounds=active[:12],
                       active_joint=bool(active[12:].any()),
                       note=f"{status_b}: certified by daqp and the KKT conditions alone")
            return out
    out["note"] = f"daqp: {status_a}; quadprog: {status_b}"
    if "infeasible" in (status_a, status_b):
        out["margin"] = phase_one(p, facets=facets)
    return out


def compute_reference(pset: problems.ProblemSet) -> Reference:
    """The reference of every instance of ``pset`` (no cache)."""
    n = len(pset)
    L, Y = (np.asarray(pset.L), np.asarray(pset.Y)) if n else ((), ())
    results = [_solve_one(p, L[i], Y[i]) for i, p in enumerate(pset)]
    verdict = np.array([r["verdict"] for r in results], dtype=str) if n else np.zeros(0, dtype=str)
    f = np.array([r["f"] for r in results], dtype=float).reshape(n, 12)
    weights = np.asarray(pset.weights) if n else np.zeros((0, 12))
    optimal = verdict == "optimal"
    cost = np.where(optimal, 0.5 * np.einsum("ij,ij,ij->i", f, weights, f), np.nan)
    active_bounds = np.array([r["active_bounds"] for r in results], dtype=bool).reshape(n, 12)
    active_joint = np.array([r["active_joint"] for r in results], dtype=bool)
    active_contact = np.array([r["active_contact"] for r in results], dtype=bool)
    col = lambda k: np.array([r[k] for r in results], dtype=float)
    text = lambda k: np.array([r[k] for r in results], dtype=str) if n else np.zeros(0, dtype=str)
    pyramid_f = np.array([r["pyramid_f"] for r in results], dtype=float).reshape(n, 12)
    pyramid_verdict = text("pyramid_verdict")
    pyramid_cost = np.where(pyramid_verdict == "optimal", 0.5 * np.einsum("ij,ij,ij->i", pyramid_f, weights, pyramid_f),
                            np.nan)
    return Reference(
        set_name=pset.name, key=reference_key(pset), verdict=verdict, f=f, cost=cost,
        active=active_bounds.any(axis=1) | active_joint | active_contact, active_bounds=active_bounds,
        active_joint=active_joint, primal=col("primal"), stationarity=col("stationarity"),
        complementarity=col("complementarity"), solver_gap=col("solver_gap"), margin=col("margin"),
        note=text("note"), active_contact=active_contact, pyramid_verdict=pyramid_verdict, pyramid_f=pyramid_f,
        pyramid_cost=pyramid_cost, pyramid_note=text("pyramid_note"), grip_min=col("grip_min"),
    )


# ----------------------------------------------------------------------------------------------------
# The cache

_HASHED_FIELDS = ("mass", "inertia", "r1", "r2", "accel", "omega", "alpha", "gravity", "lower", "upper", "weights")
_HASHED_ARMS = ("J1", "J2", "bias1", "bias2", "tau_max1", "tau_max2")


def reference_key(pset: problems.ProblemSet) -> str:
    """Hex digest over the set's name, options, every number the reference depends on, solver versions
    and ``CODE_VERSION``."""
    from importlib.metadata import version

    h = hashlib.sha256()
    head = {"set": pset.name, "options": pset.options, "code": CODE_VERSION,
            "daqp": version("daqp"), "quadprog": version("quadprog")}
    if pset.has_contacts:
        head.update(clarabel=version("clarabel"), scs=version("scs"))
    h.update(json.dumps(head, sort_keys=True, default=str).encode())
    for p in pset:
        for name in _HASHED_FIELDS:
            h.update(np.ascontiguousarray(getattr(p, name), dtype=float).tobytes())
        if p.arms is not None:
            for name in _HASHED_ARMS:
                a = np.ascontiguousarray(getattr(p.arms, name), dtype=float)
                h.update(str(a.shape).encode())
                h.update(a.tobytes())
        if p.contacts is not None:
            for c in p.contacts:
                h.update(np.ascontiguousarray([*c.frame.ravel(), c.mu, c.half_x, c.half_y], dtype=float).tobytes())
        h.update(b"|")
    return h.hexdigest()


def default_cache_dir() -> Path:
    """``$LDBENCH_CACHE/reference``, else ``$XDG_CACHE_HOME/ldbench/reference``, else ``~/.cache/ldbench/reference``."""
    if os.environ.get("LDBENCH_CACHE"):
        return Path(os.environ["LDBENCH_CACHE"]) / "reference"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "ldbench" / "reference"


def get_reference(pset: problems.ProblemSet, cache_dir=None, *, refresh: bool = False) -> Reference:
    """The reference of ``pset``, computed once and then read from the cache (``refresh`` recomputes)."""
    key = reference_key(pset)
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    safe_name = "".join(c if c.isalnum() or c in "-_" else "_" for c in pset.name) or "set"
    path = directory / f"{safe_name}-{key[:20]}.npz"
    if not refresh and path.exists():
        try:
            ref = Reference.load(path)
            if ref.key == key and len(ref) == len(pset):
                return ref
        except (OSError, ValueError) as exc:  # a damaged file is recomputed and replaced
            warnings.warn(f"reference cache entry {str(path)!r} is damaged ({exc}); computed again", stacklevel=2)
    ref = compute_reference(pset)
    try:
        ref.save(path)
    except OSError as exc:  # a read-only cache only costs the recomputation next time
        warnings.warn(f"reference of set {pset.name!r} not cached at {str(path)!r}: {exc}", stacklevel=2)
    return ref
