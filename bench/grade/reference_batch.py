"""The reference of the rigid-grasp instances of a set in array form (DESIGN section 5).

The same QP, the same two exact solvers, the same certificate and the same decision as
``reference._solve_linear``, arranged for speed: the constraint rows of a whole chunk of instances are
stacked (``stacked_rows``), DAQP and quadprog are called in one tight loop on arrays built in advance
(the same numbers in the same layout as the per-instance code, so their answers are bit for bit the same),
and the KKT conditions of both answers are checked for the whole chunk at once (``kkt_batch``).

``kkt_batch`` computes the residuals of ``certificate._kkt`` with the multipliers found by a least-squares
solve (Householder QR, compiled: ``_multipliers_one``) instead of a bounded least-squares (BVLS) solve per
instance. Where the columns of the
stationarity system have full rank and every limit multiplier comes out > 0, that solution is the unique
minimiser BVLS finds, so the residuals are the same up to rounding; an instance is taken as certified only
there and when each residual is at most ``SURE`` times its tolerance. Every other instance (an answer
missing, a residual near its tolerance, a degenerate or rank-deficient active set, the solvers apart by more
than ``AGREE_TOL``) goes through ``reference._decide`` with the exact per-instance certificate, and so does
infeasibility (the phase-one LP runs only where both solvers report it). Every verdict is therefore the
one the per-instance code gives; tests/test_reference_batch.py checks it on every default set.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import grade_kernels, native_qp
from .certificate import (
    ACTIVE_TOL, CANDIDATE_TOL, COMPLEMENTARITY_TOL, PRIMAL_TOL, STATIONARITY_TOL, Rows,
    solve_phase_one,
)

CHUNK = 2048   # instances per chunk: the stacked rows take about 1.2 KB (more with arms) per instance
SURE = 1e-2    # a residual at most SURE x its tolerance cannot cross it by rounding
_RANK_TOL = 1e-10
_TINY = np.finfo(float).tiny
_DAQP_INF = 1e30
_QUADPROG_ERRORS = {2: "matrix G is not positive definite"}  # qpgen2_'s codes, in the wrapper's words


@dataclass(frozen=True)
class StackedRows:
    """``lower <= G f <= upper`` of n instances with the same number of rows: G (n, m, 12), lower and
    upper (n, m); rows 12 .. 12 + n_joint - 1 are joint-torque rows (as ``certificate.limit_rows``)."""

    G: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    n_joint: int

    def __len__(self) -> int:
        return self.G.shape[0]

    def rows(self, i: int) -> Rows:
        """Instance i's rows as ``certificate.Rows``."""
        return Rows(self.G[i], self.lower[i], self.upper[i], self.n_joint)


def stacked_rows(lower: np.ndarray, upper: np.ndarray, arms: dict | None = None) -> StackedRows:
    """The rows of ``certificate.limit_rows`` for n instances at once: the 12 bounds on f and, with
    ``arms`` (stacked ``J1, J2`` (n, 6, N_i), ``bias1, bias2``, ``tau_max1, tau_max2`` (n, N_i)), the
    joint-torque rows ``-tau_max_i - bias_i <= J_i^T f_i <= tau_max_i - bias_i`` (eq. 1)."""
    n = lower.shape[0]
    G, lo, hi = [np.broadcast_to(np.eye(12), (n, 12, 12))], [lower], [upper]
    n_joint = 0
    if arms is not None:
        for i in (1, 2):
            J, bias, tau = arms[f"J{i}"], arms[f"bias{i}"], arms[f"tau_max{i}"]
            block = np.zeros((n, J.shape[2], 12))
            block[:, :, 6 * (i - 1):6 * i] = J.transpose(0, 2, 1)
            G.append(block)
            lo.append(-tau - bias)
            hi.append(tau - bias)
            n_joint += J.shape[2]
    return StackedRows(np.ascontiguousarray(np.concatenate(G, axis=1)), np.concatenate(lo, axis=1),
                       np.concatenate(hi, axis=1), n_joint)


def kkt_batch(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: StackedRows, f: np.ndarray) -> dict[str, np.ndarray]:
    """``certificate._kkt`` for n instances at once (module docstring): ``primal``, ``stationarity``,
    ``complementarity`` (n,), ``active_lower``, ``active_upper`` (n, m) and ``sure`` (n,), True where the
    instance is certified (every residual at most ``SURE`` x its tolerance, multipliers unique and > 0)."""
    return _kkt_many(w, L, Y, rows, [f])[0]


def kkt_pair(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: StackedRows, fa: np.ndarray, fb: np.ndarray
             ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``kkt_batch`` of two answers of the same instances."""
    ka, kb = _kkt_many(w, L, Y, rows, [fa, fb])
    return ka, kb


def _kkt_many(w, L, Y, rows: StackedRows, answers: list) -> list[dict[str, np.ndarray]]:
    parts = [_residuals(w, L, Y, rows, f) for f in answers]
    n = rows.lower.shape[0]
    out = []
    for p in parts:
        # Stationarity: -grad = L^T nu + sum over candidate rows of (+G_j or -G_j) mu_j, mu_j >= 0
        stationarity, comp, full_rank, positive = _multipliers()(
            np.ascontiguousarray(L), rows.G, p["grad"], p["cand_up"], p["cand_lo"], p["up_slack"], p["lo_slack"],
            p["fw"]) if n else (np.zeros(0), np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))
        sure = (p["finite"] & full_rank & positive & (p["primal"] <= SURE * PRIMAL_TOL)
                & (stationarity <= SURE * STATIONARITY_TOL) & (comp <= SURE * COMPLEMENTARITY_TOL))
        out.append({"primal": p["primal"], "stationarity": stationarity, "complementarity": comp,
                    "active_lower": p["lo_slack"] <= ACTIVE_TOL * p["unit_lo"],
                    "active_upper": p["up_slack"] <= ACTIVE_TOL * p["unit_up"], "sure": sure})
    return out


def _multipliers_one(L, G, grad, cand_up, cand_lo, up_slack, lo_slack, fw):  # pragma: no cover - compiled
    """The least-squares multipliers of ``_kkt_many`` for n instances: per instance, the columns ``L^T``
    and ``+G_j`` (row j near its upper limit) or ``-G_j`` (near its lower limit), in the order of
    ``certificate._kkt`` (upper-limit rows, then lower-limit rows, each in row order), factored by
    Householder QR; the relative stationarity residual, the complementarity residual, whether the columns
    have full rank (every |R_kk| > _RANK_TOL max |R_kk|) and whether every limit multiplier is > 0."""
    n, m = cand_up.shape
    stationarity, comp = np.empty(n), np.empty(n)
    full_rank, positive = np.zeros(n, np.bool_), np.zeros(n, np.bool_)
    A = np.empty((12, 12))
    row = np.empty(12, np.int64)
    sign = np.empty(12)
    for i in range(n):
        c = 0
        for side in range(2):
            cand = cand_up if side == 0 else cand_lo
            for j in range(m):
                if cand[i, j]:
                    if 6 + c < 12:
                        row[c] = j
                        sign[c] = 1.0 if side == 0 else -1.0
                    c += 1
        if 6 + c > 12:  # more columns than the 12 rows: the multipliers cannot be unique
            stationarity[i], comp[i] = np.nan, np.nan
            continue
        k = 6 + c
        for r in range(12):
            for q in range(6):
                A[r, q] = L[i, q, r]
            for q in range(c):
                A[r, 6 + q] = sign[q] * G[i, row[q], r]
        cols = A[:, :k].copy()
        b = np.empty(12)
        for r in range(12):
            b[r] = -grad[i, r]
        # Householder QR of A (12, k), applied to b as it goes: A becomes R above its diagonal
        diag_min, diag_max, diag_nan = np.inf, 0.0, False
        for q in range(k):
            norm = 0.0
            for r in range(q, 12):
                norm += A[r, q] * A[r, q]
            norm = np.sqrt(norm)
            alpha = -norm if A[q, q] >= 0 else norm
            v0 = A[q, q] - alpha
            vnorm2 = v0 * v0
            for r in range(q + 1, 12):
                vnorm2 += A[r, q] * A[r, q]
            if vnorm2 > 0:
                A[q, q] = v0
                for t in range(q + 1, k):
                    dot = 0.0
                    for r in range(q, 12):
                        dot += A[r, q] * A[r, t]
                    scale = 2.0 * dot / vnorm2
                    for r in range(q, 12):
                        A[r, t] -= scale * A[r, q]
                dot = 0.0
                for r in range(q, 12):
                    dot += A[r, q] * b[r]
                scale = 2.0 * dot / vnorm2
                for r in range(q, 12):
                    b[r] -= scale * A[r, q]
            A[q, q] = alpha
            d = abs(alpha)
            diag_min, diag_max, diag_nan = min(diag_min, d), max(diag_max, d), diag_nan or d != d
        rank_ok = not diag_nan and diag_min > _RANK_TOL * max(diag_max, _TINY)
        y = np.zeros(k)
        if rank_ok:
            for q in range(k - 1, -1, -1):
                acc = b[q]
                for t in range(q + 1, k):
                    acc -= A[q, t] * y[t]
                y[q] = acc / A[q, q]
        else:  # R taken as the identity, as a solve that cannot be trusted: the residuals still come out
            for q in range(k):
                y[q] = b[q]
        # NaN propagates as in numpy's max (the scalar max and min here would drop it)
        top, size, nan = 0.0, 0.0, False
        for r in range(12):
            acc, terms = grad[i, r], abs(grad[i, r])
            for q in range(k):
                acc += cols[r, q] * y[q]
                terms += abs(cols[r, q]) * abs(y[q])
            top, size, nan = max(top, abs(acc)), max(size, terms), nan or acc != acc or terms != terms
        stationarity[i] = np.nan if nan else top / max(size, _TINY)
        mu = np.zeros(m)
        ok = True
        for q in range(c):
            mu[row[q]] += sign[q] * y[6 + q]
            ok = ok and y[6 + q] > 0
        worst, nan = 0.0, fw[i] != fw[i]
        for j in range(m):
            slack = abs(up_slack[i, j]) if mu[j] > 0 else (abs(lo_slack[i, j]) if mu[j] < 0 else 0.0)
            v = abs(mu[j]) * slack
            worst, nan = max(worst, v), nan or v != v
        comp[i] = np.nan if nan else worst / max(fw[i], _TINY)
        full_rank[i], positive[i] = rank_ok, ok
    return stationarity, comp, full_rank, positive


_MULTIPLIERS = None


def warm_up() -> None:
    """Load (or compile) the compiled parts: the solvers' loops and ``_multipliers_one``."""
    native_qp.warm_up()
    residuals_ready()
    empty = np.zeros((0, 12))
    _multipliers()(np.zeros((0, 6, 12)), np.zeros((0, 12, 12)), empty, empty.astype(bool), empty.astype(bool),
                   empty, empty, np.zeros(0))


def _multipliers():
    """``_multipliers_one`` compiled (once per machine, then loaded from numba's cache)."""
    global _MULTIPLIERS
    if _MULTIPLIERS is None:
        from numba import njit

        _MULTIPLIERS = njit(cache=True, nogil=True)(_multipliers_one)
    return _MULTIPLIERS


def _residuals(w, L, Y, rows: StackedRows, f: np.ndarray, compiled: bool | None = None) -> dict[str, np.ndarray]:
    """The parts of ``kkt_batch`` that need no multipliers: the primal residual, slacks, units, the rows
    near a limit, the gradient ``W f``. ``compiled``: by ``grade_kernels.residual_rows`` (numpy's operations
    in numpy's order, the same numbers; default: where the rows are the bounds alone and it passed its
    self-test) or by numpy."""
    if compiled is None:
        compiled = rows.n_joint == 0 and rows.G.shape[1] == 12 and residuals_ready()
    if compiled and grade_kernels.fits(w, L, Y, rows.lower, rows.upper, f):
        keys = ("finite", "primal", "up_slack", "lo_slack", "unit_up", "unit_lo", "grad", "cand_up", "cand_lo", "fw")
        return dict(zip(keys, grade_kernels.residual_rows(w, L, Y, rows.lower, rows.upper, f, CANDIDATE_TOL)))
    G = rows.G
    finite = np.isfinite(f).all(axis=1)
    f = np.where(finite[:, None], f, 0.0)
    absf = np.abs(f)
    r = np.abs(np.einsum("nij,nj->ni", L, f) - Y)
    size = np.maximum(np.abs(Y), np.einsum("nij,nj->ni", np.abs(L), absf))
    residual = np.maximum(r[:, :3].max(axis=1) / np.maximum(size[:, :3].max(axis=1), _TINY),
                          r[:, 3:].max(axis=1) / np.maximum(size[:, 3:].max(axis=1), _TINY))
    if rows.n_joint == 0 and G.shape[1] == 12:  # G = I: G f is f and |G| |f| is |f|, exactly
        g, row_size = f, np.maximum(absf, absf.max(axis=1)[:, None])
    else:
        g = np.einsum("nij,nj->ni", G, f)
        absG = np.abs(G)
        row_size = np.maximum(np.einsum("nij,nj->ni", absG, absf), absG.max(axis=2) * absf.max(axis=1)[:, None])
    up_slack = rows.upper - g
    lo_slack = g - rows.lower
    unit_up = np.maximum(np.maximum(row_size, np.where(np.isfinite(rows.upper), np.abs(rows.upper), 0.0)), _TINY)
    unit_lo = np.maximum(np.maximum(row_size, np.where(np.isfinite(rows.lower), np.abs(rows.lower), 0.0)), _TINY)
    excess = np.maximum(np.maximum(-up_slack / unit_up, -lo_slack / unit_lo), 0.0)
    grad = w * f
    return {"finite": finite, "primal": np.maximum(residual, excess.max(axis=1, initial=0.0)),
            "up_slack": up_slack, "lo_slack": lo_slack, "unit_up": unit_up, "unit_lo": unit_lo, "grad": grad,
            "cand_up": up_slack <= CANDIDATE_TOL * unit_up, "cand_lo": lo_slack <= CANDIDATE_TOL * unit_lo,
            "fw": np.einsum("ni,ni->n", f, grad)}


def _residuals_self_test() -> str:
    """'' when ``_residuals`` compiled gives numpy's numbers on drawn instances (answers inside, on and beyond
    the bounds, infinite bounds, a non-finite answer), else what differs. A zero of the primal residual may
    differ in its sign alone, which no comparison sees."""
    rng = np.random.default_rng(11)
    n = 64
    w = rng.uniform(0.5, 2.0, (n, 12))
    L = rng.standard_normal((n, 6, 12))
    f = rng.standard_normal((n, 12))
    Y = np.einsum("nij,nj->ni", L, f) + np.where(rng.uniform(size=(n, 6)) < 0.5, 0.0, 1e-9)
    lower, upper = f - rng.uniform(0, 1, (n, 12)), f + rng.uniform(0, 1, (n, 12))
    upper[::5] = f[::5]
    lower[1::7, :3] = -np.inf
    upper[2::9, 6:] = np.inf
    lower[3::11] = f[3::11] + 0.1
    f[4, 3] = np.nan
    f[5] = 0.0
    L[6, 2, :2], f[6, :2] = (1e300, -1e300), (1e10, 1e10)  # L f overflows to inf - inf: a NaN residual
    L[7, 0, 0] = 1e308
    rows = StackedRows(np.ascontiguousarray(np.broadcast_to(np.eye(12), (n, 12, 12))), lower, upper, 0)
    want, got = _residuals(w, L, Y, rows, f, compiled=False), _residuals(w, L, Y, rows, f, compiled=True)
    for key, a in want.items():
        b = got[key]
        if a.shape != b.shape or a.dtype != b.dtype or not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
            return f"{key} differs from numpy's"
        if key != "primal" and a.dtype.kind == "f" and not (a.view(np.uint64) == b.view(np.uint64)).all():
            return f"{key} differs from numpy's in its bits"
    return ""


@functools.lru_cache(maxsize=1)
def residuals_reason() -> str:
    """'' when ``_residuals`` runs compiled (``_residuals_self_test`` passes), else why numpy serves (the same
    numbers, slower; the run says so once). Never raises."""
    try:
        return _residuals_self_test()
    except Exception as exc:  # noqa: BLE001 - numba missing, or it cannot compile: numpy serves
        return f"{type(exc).__name__}: {exc}"


def residuals_ready() -> bool:
    return residuals_reason() == ""


def solve_pair(w: np.ndarray, L: np.ndarray, Y: np.ndarray, rows: StackedRows) -> tuple[list, np.ndarray, list, np.ndarray]:
    """DAQP and quadprog on every instance (rows without an equality row ``lower == upper``; see
    ``certificate._solve_daqp`` and ``_solve_quadprog``, whose inputs these are, number for number), through
    their C entry points (``native_qp``) or, where those cannot be trusted, their Python wrappers: the two
    lists of statuses and the two answers (n, 12), NaN where a solver gave none."""
    n, m = rows.lower.shape
    direct = native_qp.available()
    H = np.zeros((n, 12, 12))
    H[:, np.arange(12), np.arange(12)] = w
    A = np.ascontiguousarray(np.concatenate([rows.G[:, 12:], L], axis=1))
    d_upper = np.ascontiguousarray(np.concatenate([np.where(np.isfinite(rows.upper), rows.upper, _DAQP_INF), Y], axis=1))
    d_lower = np.ascontiguousarray(np.concatenate([np.where(np.isfinite(rows.lower), rows.lower, -_DAQP_INF), Y], axis=1))
    sense = np.zeros(m + 6, dtype=np.intc)
    sense[-6:] = 5
    x, flag = (native_qp.solve_daqp if direct else _daqp_wrapped)(H, A, d_upper, d_lower, sense)
    solved = flag >= 1
    fa = np.where(solved[:, None], x, np.nan)
    status_a = ["optimal"] * n
    for i in np.flatnonzero(~solved):
        status_a[i] = "infeasible" if flag[i] in (-1, -6) else f"daqp exitflag {flag[i]}"
    # quadprog: C^T x >= b with L f = Y first; the columns depend on which limits are finite, so the
    # instances are grouped by that pattern and each group's matrices are built at once (as C^T: row j of
    # Ct is column j of C, the layout of the wrapper's Fortran copy).
    fb, status_b = np.full((n, 12), np.nan), ["optimal"] * n
    up, lo = np.isfinite(rows.upper), np.isfinite(rows.lower)
    if up.all() and lo.all():
        groups = [np.arange(n)] if n else []
    else:
        _, group = np.unique(np.packbits(np.concatenate([up, lo], axis=1), axis=1), axis=0, return_inverse=True)
        group = group.reshape(-1)
        groups = [np.flatnonzero(group == g) for g in np.unique(group)]
    for members in groups:
        u, l = np.flatnonzero(up[members[0]]), np.flatnonzero(lo[members[0]])
        every = len(members) == n
        Gm, Lm = (rows.G, L) if every else (rows.G[members], L[members])
        Ct = np.empty((len(members), 6 + len(u) + len(l), 12))
        Ct[:, :6] = Lm
        np.negative(Gm if len(u) == m else Gm[:, u], out=Ct[:, 6:6 + len(u)])
        Ct[:, 6 + len(u):] = Gm if len(l) == m else Gm[:, l]
        b = np.empty((len(members), Ct.shape[1]))
        b[:, :6] = Y if every else Y[members]
        np.negative((rows.upper if every else rows.upper[members])[:, u], out=b[:, 6:6 + len(u)])
        b[:, 6 + len(u):] = (rows.lower if every else rows.lower[members])[:, l]
        x, code = (native_qp.solve_quadprog if direct else _quadprog_wrapped)(H if every else H[members], Ct, b, 6)
        fb[members[code == 0]] = x[code == 0]
        for i, c in zip(members[code != 0], code[code != 0]):
            status_b[i] = "infeasible" if c == 1 else f"quadprog: {_QUADPROG_ERRORS.get(c, c)}"
    return status_a, fa, status_b, fb


def _daqp_wrapped(H, A, upper, lower, sense):
    """``native_qp.solve_daqp`` through ``daqp.solve``."""
    import daqp

    x, flag = np.full((len(H), H.shape[1]), np.nan), np.empty(len(H), dtype=np.intc)
    zeros = np.zeros(H.shape[1])
    for i in range(len(H)):
        x[i], _, flag[i], _ = daqp.solve(H[i], zeros, A[i], upper[i], lower[i], sense, primal_tol=1e-12,
                                         iter_limit=10000)
    return x, flag


def _quadprog_wrapped(H, Ct, b, meq):
    """``native_qp.solve_quadprog`` through ``quadprog.solve_qp``; the code is the error message where the
    wrapper raises one other than inconsistent constraints."""
    import quadprog

    x, code = np.full((len(H), H.shape[1]), np.nan), np.zeros(len(H), dtype=object)
    zeros = np.zeros(H.shape[1])
    for i in range(len(H)):
        try:
            x[i] = quadprog.solve_qp(H[i], zeros, np.ascontiguousarray(Ct[i].T), b[i], meq)[0]
        except ValueError as exc:
            code[i] = 1 if "inconsistent" in str(exc) else str(exc)
    return x, code


def phase_one_batch(rows: StackedRows, L: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """``certificate.phase_one_rows`` of n instances (n,), in order: the LPs' matrices are built for each
    group of instances with the same finite limits at once, and each LP is the one ``phase_one_rows``
    passes to HiGHS, number for number."""
    n, m = rows.lower.shape
    if not n:
        return np.zeros(0)
    up, lo = np.isfinite(rows.upper), np.isfinite(rows.lower)
    # Rows.scale: the largest finite |limit| of a row, else 1 (every stacked row is a bound or joint row)
    scale = np.maximum(np.where(lo, np.abs(rows.lower), 0.0), np.where(up, np.abs(rows.upper), 0.0))
    scale = np.where(scale > 0, scale, 1.0)
    margins, lp = np.zeros(n), [None] * n
    _, group = np.unique(np.packbits(np.concatenate([up, lo], axis=1), axis=1), axis=0, return_inverse=True)
    group = group.reshape(-1)
    for g in np.unique(group):
        members = np.flatnonzero(group == g)
        u, l = np.flatnonzero(up[members[0]]), np.flatnonzero(lo[members[0]])
        if not (len(u) or len(l)):
            continue  # nothing to violate: 0
        n_ub = len(u) + len(l)
        A = np.zeros((len(members), n_ub + 6, 13))
        A[:, :len(u), :12] = rows.G[members][:, u]
        A[:, :len(u), 12] = -scale[members][:, u]
        A[:, len(u):n_ub, :12] = -rows.G[members][:, l]
        A[:, len(u):n_ub, 12] = -scale[members][:, l]
        A[:, n_ub:, :12] = L[members]
        At = np.ascontiguousarray(A.transpose(0, 2, 1))          # (k, 13, rows): column after column
        nonzero = At != 0
        start = np.zeros((len(members), 13), dtype=np.int32)
        np.cumsum(nonzero.sum(axis=2)[:, :-1], axis=1, out=start[:, 1:])
        count = nonzero.reshape(len(members), -1).sum(axis=1)
        ends = np.cumsum(count)
        index = np.nonzero(nonzero)[2].astype(np.int32)
        value = At[nonzero]
        bound = np.concatenate([rows.upper[members][:, u], -rows.lower[members][:, l]], axis=1)
        for t, i in enumerate(members):
            a, z = ends[t] - count[t], ends[t]
            lp[i] = (start[t], index[a:z], value[a:z], bound[t], Y[i])
    for i in range(n):  # in the instances' order, as the per-instance code solves them
        if lp[i] is not None:
            margins[i] = solve_phase_one(*lp[i])
    return margins


def solver_gap(fa: np.ndarray, fb: np.ndarray) -> np.ndarray:
    """``|fa - fb|_inf / |fa|_inf`` per instance (as ``reference._solve_linear``)."""
    return np.abs(fa - fb).max(axis=1) / np.maximum(np.abs(fa).max(axis=1), _TINY)
