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

from . import contact_reference, reference_batch
from .certificate import (  # noqa: F401 - the certificate's names are part of this module's interface
    ACTIVE_TOL, AGREE_TOL, APEX_DIRECTIONS, CANDIDATE_TOL, COMPLEMENTARITY_TOL, INFEASIBLE_MARGIN, KKT,
    PRIMAL_TOL, STATIONARITY_TOL, Rows, _kkt, _solve_daqp, _solve_quadprog, check_kkt, contact_rows, limit_rows,
    phase_one, phase_one_rows, solve_quadprog_guarded,
)

# Bump when anything that changes the stored numbers changes.
CODE_VERSION = "6"
VERDICTS = ("optimal", "infeasible", "flagged")
PYRAMID_FACETS = DEFAULT_FACETS  # sides of the pyramid reference (the methods' default)

def warm_up() -> None:
    """Import what the reference uses only on some instances (the per-instance KKT check's bounded least
    squares, the solvers and the phase-one LP) and load its compiled loops: in a fresh process the first of
    those instances would otherwise pay half a second of imports."""
    import daqp  # noqa: F401
    import highspy  # noqa: F401
    import quadprog  # noqa: F401
    from scipy.linalg import null_space, qr  # noqa: F401
    from scipy.optimize import lsq_linear  # noqa: F401

    reference_batch.warm_up()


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
        out = _solve_linear(w, L, Y, limit_rows(p))
        out.update(pyramid_verdict=out["verdict"], pyramid_f=out["f"], pyramid_note=out["note"], grip_min=np.nan,
                   active_contact=False)
        return out
    out = contact_reference.solve_exact(p, w, L, Y, limit_rows(p))
    pyramid = _solve_linear(w, L, Y, limit_rows(p, facets=PYRAMID_FACETS), PYRAMID_FACETS)
    out.update(pyramid_verdict=pyramid["verdict"], pyramid_f=pyramid["f"], pyramid_note=pyramid["note"])
    return out


def _solve_linear(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows, facets: int | None = None) -> dict:
    """The QP reference (module docstring) over the linear ``rows`` (no cones)."""
    if not rows.limited.any():
        return _decide_closed_form(w, L, Y, rows, weighted_min_norm(w, L, Y))
    status_a, fa = _solve_daqp(w, L, Y, rows)
    status_b, fb = (_solve_quadprog if facets is None else solve_quadprog_guarded)(w, L, Y, rows)
    return _decide(w, L, Y, rows, status_a, fa, status_b, fb)


def _blank() -> dict:
    return {"verdict": "flagged", "f": np.full(12, np.nan), "primal": np.nan, "stationarity": np.nan,
            "complementarity": np.nan, "solver_gap": np.nan, "margin": np.nan, "note": "",
            "active_bounds": np.zeros(12, bool), "active_joint": False}


def _decide_closed_form(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows, f: np.ndarray) -> dict:
    """The verdict on the closed-form optimum ``f`` of an instance without limits."""
    out = _blank()
    kkt = _kkt(w, L, Y, rows, f)
    out.update(verdict="optimal" if kkt.ok else "flagged", f=f, primal=kkt.primal,
               stationarity=kkt.stationarity, complementarity=kkt.complementarity, solver_gap=0.0,
               note="" if kkt.ok else f"closed form fails KKT: {kkt.failures()}")
    return out


def _decide(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: Rows, status_a: str, fa: np.ndarray | None,
            status_b: str, fb: np.ndarray | None, margin: float | None = None) -> dict:
    """The verdict on the two solvers' answers (module docstring): both certified by ``check_kkt`` and
    agreeing, infeasible by both and the phase-one LP, or flagged with a note saying why. ``margin`` is
    the phase-one LP's value where it was computed already (``needs_phase_one``)."""
    out = _blank()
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
        margin = phase_one_rows(rows, L, Y) if margin is None else margin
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
        out["margin"] = phase_one_rows(rows, L, Y) if margin is None else margin
    return out


def needs_phase_one(status_a: str, fa_given: bool, status_b: str, fb_given: bool) -> bool:
    """Whether ``_decide`` solves the phase-one LP on these outcomes of the two solvers."""
    return not (fa_given and fb_given) and "infeasible" in (status_a, status_b)


_FLOAT_FIELDS = ("primal", "stationarity", "complementarity", "solver_gap", "margin", "grip_min")


def compute_reference(pset: problems.ProblemSet, keyed: bool = True) -> Reference:
    """The reference of every instance of ``pset`` (no cache): rigid grasps in array form, a chunk at a
    time (``reference_batch``), contact grasps one by one. ``keyed=False`` leaves ``key`` empty (a reference
    that will not be cached, such as a worker's share of a set: the digest costs about 1 us per instance)."""
    n = len(pset)
    L, Y = (np.asarray(pset.L), np.asarray(pset.Y)) if n else (np.zeros((0, 6, 12)), np.zeros((0, 6)))
    weights = np.asarray(pset.weights) if n else np.zeros((0, 12))
    out = {"verdict": np.full(n, "flagged", dtype=object), "f": np.full((n, 12), np.nan),
           "note": np.full(n, "", dtype=object), "active_bounds": np.zeros((n, 12), bool),
           "active_joint": np.zeros(n, bool), "active_contact": np.zeros(n, bool),
           **{k: np.full(n, np.nan) for k in _FLOAT_FIELDS}}
    contact = np.asarray(pset.contact_arrays["present"], dtype=bool) if n else np.zeros(0, bool)
    rigid = np.flatnonzero(~contact)
    shapes = _arm_shapes(pset) if len(rigid) else []
    for start in range(0, len(rigid), reference_batch.CHUNK):
        for idx, arms in _arm_groups(pset, rigid[start:start + reference_batch.CHUNK], shapes):
            _rigid_reference(idx, weights[idx], L[idx], Y[idx], pset.lower[idx], pset.upper[idx], arms, out)
    pyramid = {"verdict": out["verdict"].copy(), "f": out["f"].copy(), "note": out["note"].copy()}
    for i in np.flatnonzero(contact):
        r = _solve_one(pset[int(i)], L[i], Y[i])
        _store(out, i, r)
        pyramid["verdict"][i], pyramid["f"][i], pyramid["note"][i] = r["pyramid_verdict"], r["pyramid_f"], r["pyramid_note"]
    verdict, pyramid_verdict = out["verdict"].astype(str), pyramid["verdict"].astype(str)
    f, pyramid_f = out["f"], pyramid["f"]
    cost = np.where(verdict == "optimal", 0.5 * np.einsum("ij,ij,ij->i", f, weights, f), np.nan)
    pyramid_cost = np.where(pyramid_verdict == "optimal", 0.5 * np.einsum("ij,ij,ij->i", pyramid_f, weights, pyramid_f),
                            np.nan)
    return Reference(
        set_name=pset.name, key=reference_key(pset) if keyed else "", verdict=verdict, f=f, cost=cost,
        active=out["active_bounds"].any(axis=1) | out["active_joint"] | out["active_contact"],
        active_bounds=out["active_bounds"], active_joint=out["active_joint"],
        **{k: out[k] for k in _FLOAT_FIELDS}, note=out["note"].astype(str), active_contact=out["active_contact"],
        pyramid_verdict=pyramid_verdict, pyramid_f=pyramid_f, pyramid_cost=pyramid_cost,
        pyramid_note=pyramid["note"].astype(str),
    )


def _store(out: dict, i: int, r: dict) -> None:
    for k in ("verdict", "f", "note", "active_bounds", "active_joint", *_FLOAT_FIELDS):
        if k in r:
            out[k][i] = r[k]
    out["active_contact"][i] = bool(r.get("active_contact", False))


def _arm_groups(pset: problems.ProblemSet, idx: np.ndarray, every: list | None = None):
    """The instances ``idx`` in groups of one arms shape: (positions, stacked arms fields or None);
    ``every`` is ``_arm_shapes(pset)`` if the caller has it already."""
    every = _arm_shapes(pset) if every is None else every
    dofs = [every[0]] * len(idx) if len(every) == 1 else [every[int(i)] for i in idx]
    for shape in dict.fromkeys(dofs):
        members = idx[[d == shape for d in dofs]]
        if shape is None:
            yield (idx if len(members) == len(idx) else members), None
        else:
            sub = pset[members]
            yield members, {a: np.asarray(sub.arm_array(a)) for a in ("J1", "J2", "bias1", "bias2", "tau_max1", "tau_max2")}


def _arm_shapes(pset: problems.ProblemSet) -> list:
    """``pset.arm_dofs``, or the one shape of all its instances as a list of one."""
    every = pset.arm_dofs
    return every[:1] if every and every.count(every[0]) == len(every) else every


def _rigid_reference(idx: np.ndarray, w: np.ndarray, L: np.ndarray, Y: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, arms: dict | None, out: dict) -> None:
    """The reference of rigid-grasp instances ``idx`` (module ``reference_batch``), written into ``out``."""
    rows = reference_batch.stacked_rows(np.asarray(lower), np.asarray(upper), arms)
    limited = (np.isfinite(rows.lower) | np.isfinite(rows.upper)).any(axis=1)
    equal = (np.isfinite(rows.lower) & (rows.lower == rows.upper)).any(axis=1)
    for j in np.flatnonzero(equal):  # equality rows: the per-instance path (independent_equalities)
        _store(out, idx[j], _solve_linear(w[j], L[j], Y[j], rows.rows(j)))
    free = np.flatnonzero(~limited)
    if free.size:
        f = np.array([weighted_min_norm(w[j], L[j], Y[j]) for j in free]).reshape(-1, 12)
        sub = reference_batch.StackedRows(rows.G[free], rows.lower[free], rows.upper[free], rows.n_joint)
        k = reference_batch.kkt_batch(w[free], L[free], Y[free], sub, f)
        for t, j in enumerate(free):
            if k["sure"][t]:
                _store(out, idx[j], {"verdict": "optimal", "f": f[t], "primal": k["primal"][t], "solver_gap": 0.0,
                                     "stationarity": k["stationarity"][t], "complementarity": k["complementarity"][t]})
            else:
                _store(out, idx[j], _decide_closed_form(w[j], L[j], Y[j], rows.rows(j), f[t]))
    qp = np.flatnonzero(limited & ~equal)
    if not qp.size:
        return
    if qp.size < len(idx):
        rows = reference_batch.StackedRows(rows.G[qp], rows.lower[qp], rows.upper[qp], rows.n_joint)
        w, L, Y = w[qp], L[qp], Y[qp]
    sub = rows
    status_a, fa, status_b, fb = reference_batch.solve_pair(w, L, Y, sub)
    ka, kb = reference_batch.kkt_pair(w, L, Y, sub, fa, fb)
    with np.errstate(invalid="ignore"):
        gap = reference_batch.solver_gap(fa, fb)
    sure = ka["sure"] & kb["sure"] & (gap <= AGREE_TOL)
    where = idx[qp]
    ok = where[sure]
    active = ka["active_lower"][sure] | ka["active_upper"][sure]
    out["verdict"][ok] = "optimal"
    out["f"][ok] = fa[sure]
    for name in ("primal", "stationarity", "complementarity"):
        out[name][ok] = ka[name][sure]
    out["solver_gap"][ok] = gap[sure]
    out["active_bounds"][ok] = active[:, :12]
    out["active_joint"][ok] = active[:, 12:].any(axis=1)
    rest = np.flatnonzero(~sure)
    lp = rest[[needs_phase_one(status_a[t], status_a[t] == "optimal", status_b[t], status_b[t] == "optimal")
               for t in rest]]
    margin = dict(zip(lp, reference_batch.phase_one_batch(
        reference_batch.StackedRows(sub.G[lp], sub.lower[lp], sub.upper[lp], sub.n_joint), L[lp], Y[lp])))
    for t in rest:
        _store(out, where[t], _decide(w[t], L[t], Y[t], sub.rows(t), status_a[t], fa[t] if status_a[t] == "optimal" else None,
                                      status_b[t], fb[t] if status_b[t] == "optimal" else None, margin.get(t)))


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
    if len(pset):
        for name in _HASHED_FIELDS:
            h.update(np.ascontiguousarray(getattr(pset, name), dtype=float).tobytes())
        for idx, arms in _arm_groups(pset, np.arange(len(pset))):
            h.update(np.ascontiguousarray(idx, dtype=np.int64).tobytes())
            for name in _HASHED_ARMS if arms is not None else ():
                a = np.ascontiguousarray(arms[name], dtype=float)
                h.update(str(a.shape).encode())
                h.update(a.tobytes())
        if pset.has_contacts:
            c = pset.contact_arrays
            for name in ("present", "frame", "mu", "half"):
                h.update(np.ascontiguousarray(c[name]).tobytes())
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
