"""The per-row arithmetic of grading compiled: numpy's operations in numpy's order, so the same bits.

``metrics.evaluate_arrays`` spends most of its time per row in a dozen passes of small products (``einsum``
over 3, 6 or 12 terms) and in the internal-loading columns, each pass a numpy call over the whole piece. The
kernels here do those passes in one loop per instance, with every operation numpy does in the order it does
it, so that every column keeps its bits (``tests/test_metrics_exact.py``):

- ``np.einsum("ni,ni->n", a, b)`` and ``np.einsum("nij,nj->ni", A, x)`` with the summed axis contiguous in both
  operands run numpy's two-lane loop of the x86-64 baseline (``sum_of_products_contig_contig_outstride0_two``
  without FMA): lane ``k % 2`` takes ``a_k * b_k + lane``, eight terms at a time from the last pair down,
  and the result is ``(lane0 + lane1) + 0.0``. ``_dot``.
- ``np.einsum("nji,nj->ni", A, x)`` (the summed axis strided) adds ``A_ji x_j`` for ``j = 0, 1, ...`` to a zero.
- ``row_sum`` and ``row_norm`` of ``internal_loading`` add the columns from the first one; ``np.cross`` is
  ``a1 b2 - a2 b1, a2 b0 - a0 b2, a0 b1 - a1 b0``; ``np.maximum`` of values that are never a signed zero
  against an unsigned one is the larger or NaN.

The order of ``einsum`` is a property of the numpy build, not of the machine (it is compiled for the
baseline), and numba does not contract a product and a sum into an FMA unless told to; still, nothing here
is taken on trust: ``metrics.kernels_ready()`` compiles the kernels (once per machine, then from numba's cache)
and grades a test piece both ways (``self_test``), with zeros of both signs, infinities, NaN
and huge values among the answers. Only if every column agrees bit for bit are the kernels used; else numpy's
passes are, with a warning saying why. ``fits`` sends any operand whose layout would make numpy take another
loop to numpy.
"""

from __future__ import annotations

import threading

import numpy as np

_KERNELS = None


def _dot(a, b, count):  # pragma: no cover - compiled
    """``np.einsum("i,i->", a[:count], b[:count])`` over a contiguous axis, as numpy's baseline loop adds it."""
    acc0 = 0.0
    acc1 = 0.0
    k = 0
    while count - k >= 8:
        t0 = a[k + 6] * b[k + 6] + acc0
        t1 = a[k + 7] * b[k + 7] + acc1
        t0 = a[k + 4] * b[k + 4] + t0
        t1 = a[k + 5] * b[k + 5] + t1
        t0 = a[k + 2] * b[k + 2] + t0
        t1 = a[k + 3] * b[k + 3] + t1
        acc0 = a[k] * b[k] + t0
        acc1 = a[k + 1] * b[k + 1] + t1
        k += 8
    while k < count:
        acc0 = a[k] * b[k] + acc0
        acc1 = (a[k + 1] * b[k + 1] if k + 1 < count else 0.0 * 0.0) + acc1
        k += 2
    return (acc0 + acc1) + 0.0


def _nan_max(x, y):  # pragma: no cover - compiled
    """``np.maximum`` of two values that are not a +0.0 / -0.0 pair (of such a pair, the first)."""
    if x != x or y != y:
        return x + y  # a NaN
    return x if x >= y else y


def _wrench_rows(L1, L2, Y, f, w1, w2, res):  # pragma: no cover - compiled
    """``w1 = L1 f1``, ``w2 = L2 f2`` (einsum ``nij,nj->ni``), ``r = w1 + w2 - Y`` and the largest ``|r|`` of its
    force and its torque part (``res[:, 0]``, ``res[:, 1]``)."""
    for n in range(f.shape[0]):
        fn = f[n]
        for i in range(6):
            w1[n, i] = _dot(L1[n, i], fn[0:6], 6)
            w2[n, i] = _dot(L2[n, i], fn[6:12], 6)
        for part in range(2):
            m = 0.0
            for i in range(3 * part, 3 * part + 3):
                a = abs((w1[n, i] + w2[n, i]) - Y[n, i])
                m = a if i == 3 * part else _nan_max(m, a)
            res[n, part] = m


def _motion_rhs(G, f, scale, b):  # pragma: no cover - compiled
    """``b = einsum("nij,nj->ni", G, f) * scale`` (``internal_loading.motion_part``)."""
    for n in range(f.shape[0]):
        for i in range(6):
            b[n, i] = _dot(G[n, i], f[n], 12) * scale[n, i]


def _internal_rows(f, lam, scale, GM, half, frame, u, apart, w1, w2, out):  # pragma: no cover - compiled
    """The columns ``internal_loading.INTERNAL_COLUMNS`` (``out[:, k]``) from ``lam`` solved for ``b``."""
    h, fm, fi, sq = np.empty(6), np.empty(12), np.empty(12), np.empty(12)
    lF, ln, c, d = np.empty(3), np.empty(3), np.empty(6), np.empty(3)
    for n in range(f.shape[0]):
        for i in range(6):
            h[i] = (w2[n, i] - w1[n, i]) / 2.0
        out[n, 0] = np.sqrt((h[0] * h[0] + h[1] * h[1]) + h[2] * h[2])
        out[n, 1] = np.sqrt((h[3] * h[3] + h[4] * h[4]) + h[5] * h[5])
        for k in range(12):  # f_m = einsum("nji,nj->ni", G M*, lam * scale)
            acc = 0.0
            for j in range(6):
                acc = acc + GM[n, j, k] * (lam[n, j] * scale[n, j])
            fm[k] = acc + 0.0
            fi[k] = f[n, k] - fm[k]
            sq[k] = fi[k] * fi[k]
        out[n, 2] = _nan_max(np.sqrt((sq[0] + sq[1]) + sq[2]), np.sqrt((sq[6] + sq[7]) + sq[8]))
        out[n, 3] = _nan_max(np.sqrt((sq[3] + sq[4]) + sq[5]), np.sqrt((sq[9] + sq[10]) + sq[11]))
        h0, h1, h2 = half[n, 0], half[n, 1], half[n, 2]
        for i in range(3):
            lF[i] = (fi[6 + i] - fi[i]) / 2.0
        c2 = (h1 * fi[8] - h2 * fi[7], h2 * fi[6] - h0 * fi[8], h0 * fi[7] - h1 * fi[6])  # half x F2
        c1 = (h1 * fi[2] - h2 * fi[1], h2 * fi[0] - h0 * fi[2], h0 * fi[1] - h1 * fi[0])  # half x F1
        for i in range(3):
            ln[i] = (((fi[9 + i] + c2[i]) - fi[3 + i]) + c1[i]) / 2.0
        for i in range(3):
            c[i] = _dot(frame[n, i], lF, 3)
            c[3 + i] = _dot(frame[n, i], ln, 3)
        out[n, 4] = c[0]
        out[n, 5] = np.sqrt(c[1] * c[1] + c[2] * c[2])
        out[n, 6] = abs(c[3])
        out[n, 7] = np.sqrt(c[4] * c[4] + c[5] * c[5])
        for i in range(3):
            d[i] = f[n, i] - f[n, 6 + i]
        out[n, 8] = _dot(d, u[n], 3) / 2.0 if apart[n] else np.nan


def _cost_share(weights, f, w1, Y, yf2, shared, cost, share):  # pragma: no cover - compiled
    """``cost = 0.5 * einsum("ni,ni->n", weights, f * f)`` and ``share1`` (``w1_F . Y_F / |Y_F|^2`` where shared)."""
    ff = np.empty(12)
    for n in range(f.shape[0]):
        for k in range(12):
            ff[k] = f[n, k] * f[n, k]
        cost[n] = 0.5 * _dot(weights[n], ff, 12)
        share[n] = _dot(w1[n], Y[n], 3) / yf2[n] if shared[n] else np.nan


def _residual_rows(w, L, Y, lower, upper, f, candidate_tol, finite, primal, up_slack, lo_slack, unit_up, unit_lo,
                   grad, cand_up, cand_lo, fw):  # pragma: no cover - compiled
    """``reference_batch._residuals`` where the rows are the 12 bounds (G = I), per instance."""
    tiny = 2.2250738585072014e-308
    f0, absf, aL, r, size = np.empty(12), np.empty(12), np.empty(12), np.empty(6), np.empty(6)
    for n in range(f.shape[0]):
        fin = True
        for k in range(12):
            fin = fin and np.isfinite(f[n, k])
        for k in range(12):
            f0[k] = f[n, k] if fin else 0.0
            absf[k] = abs(f0[k])
        finite[n] = fin
        for q in range(6):  # L f may overflow: inf - inf is NaN, and every maximum below keeps it, as numpy's
            r[q] = abs(_dot(L[n, q], f0, 12) - Y[n, q])
            for k in range(12):
                aL[k] = abs(L[n, q, k])
            size[q] = _nan_max(abs(Y[n, q]), _dot(aL, absf, 12))
        rf = _nan_max(_nan_max(r[0], r[1]), r[2]) / _nan_max(_nan_max(_nan_max(size[0], size[1]), size[2]), tiny)
        rt = _nan_max(_nan_max(r[3], r[4]), r[5]) / _nan_max(_nan_max(_nan_max(size[3], size[4]), size[5]), tiny)
        top = absf[0]
        for k in range(1, 12):
            top = _nan_max(top, absf[k])
        worst = 0.0
        for k in range(12):
            row_size = _nan_max(absf[k], top)
            up_slack[n, k] = upper[n, k] - f0[k]
            lo_slack[n, k] = f0[k] - lower[n, k]
            bound_up = abs(upper[n, k]) if np.isfinite(upper[n, k]) else 0.0
            bound_lo = abs(lower[n, k]) if np.isfinite(lower[n, k]) else 0.0
            unit_up[n, k] = _nan_max(_nan_max(row_size, bound_up), tiny)
            unit_lo[n, k] = _nan_max(_nan_max(row_size, bound_lo), tiny)
            e = _nan_max(-up_slack[n, k] / unit_up[n, k], -lo_slack[n, k] / unit_lo[n, k])
            worst = _nan_max(worst, _nan_max(e, 0.0))
            grad[n, k] = w[n, k] * f0[k]
            cand_up[n, k] = up_slack[n, k] <= candidate_tol * unit_up[n, k]
            cand_lo[n, k] = lo_slack[n, k] <= candidate_tol * unit_lo[n, k]
        primal[n] = _nan_max(_nan_max(rf, rt), worst)
        fw[n] = _dot(f0, grad[n], 12)


def residual_rows(w, L, Y, lower, upper, f, candidate_tol: float) -> tuple:
    """``_residual_rows``' outputs, in the order of its arguments."""
    n = len(f)
    out = (np.empty(n, dtype=bool), np.empty(n), np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 12)),
           np.empty((n, 12)), np.empty((n, 12)), np.empty((n, 12), dtype=bool), np.empty((n, 12), dtype=bool),
           np.empty(n))
    _compile()["residual_rows"](w, L, Y, lower, upper, f, candidate_tol, *out)
    return out


def _factor_rows(getrf, n, A, LU, dims, lu0, lus, piv0, pivs, info0, infos):  # pragma: no cover - compiled
    """LAPACK's ``dgetrf`` of each ``A[k]`` (6 x 6), copied column by column into ``LU[k]`` as numpy's solve
    copies it for LAPACK."""
    for k in range(n):
        for i in range(6):
            for j in range(6):
                LU[k, j, i] = A[k, i, j]
        getrf(dims, dims, lu0 + k * lus, dims, piv0 + k * pivs, info0 + k * infos)


def _solve_rows(getrs, n, trans, dims, one, lu0, lus, piv0, pivs, b0, bs, info0, infos):  # pragma: no cover
    """LAPACK's ``dgetrs`` with one right-hand side ``b[k]`` (overwritten by the solution) per factored ``LU[k]``."""
    for k in range(n):
        getrs(trans, dims, one, lu0 + k * lus, dims, piv0 + k * pivs, b0 + k * bs, dims, info0 + k * infos)


_DOT, _NAN_MAX = _dot, _nan_max  # the Python functions, which the compiled kernels inline
_COMPILING = threading.Lock()      # a Dask worker grades, and builds references, in threads


def _compile():
    """The kernels, compiled on first use (once per machine, then loaded from numba's cache)."""
    global _KERNELS, _dot, _nan_max
    with _COMPILING:
        if _KERNELS is None:
            from numba import njit

            jit = njit(cache=True, nogil=True, error_model="numpy")
            inline = njit(cache=True, nogil=True, error_model="numpy", inline="always")
            _dot, _nan_max = inline(_DOT), inline(_NAN_MAX)
            _KERNELS = {name: jit(fn) for name, fn in (
                ("wrench_rows", _wrench_rows), ("motion_rhs", _motion_rhs), ("internal_rows", _internal_rows),
                ("cost_share", _cost_share), ("factor_rows", _factor_rows), ("solve_rows", _solve_rows),
                ("residual_rows", _residual_rows))}
    return _KERNELS


def fits(*arrays: np.ndarray) -> bool:
    """Whether every operand is a C-contiguous float64 array (the layout in which numpy takes the loops above)."""
    return all(type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous for a in arrays)


def wrench_rows(L1, L2, Y, f) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``w1``, ``w2`` (n, 6) and the residual's force and torque parts ``|L f - Y|_inf`` (n,), as
    ``metrics.evaluate_arrays`` computes them."""
    n = len(f)
    w1, w2, res = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 2))
    _compile()["wrench_rows"](L1, L2, Y, f, w1, w2, res)
    return w1, w2, res[:, 0].copy(), res[:, 1].copy()


def motion_rhs(G, f, scale) -> np.ndarray:
    b = np.empty((len(f), 6))
    _compile()["motion_rhs"](G, f, scale, b)
    return b


def internal_rows(f, lam, scale, GM, half, frame, u, apart, w1, w2) -> np.ndarray:
    out = np.empty((len(f), 9))
    _compile()["internal_rows"](f, lam, scale, GM, half, frame, u, apart, w1, w2, out)
    return out


def cost_share(weights, f, w1, Y, yf2, shared) -> tuple[np.ndarray, np.ndarray]:
    n = len(f)
    cost, share = np.empty(n), np.empty(n)
    _compile()["cost_share"](weights, f, w1, Y, yf2, shared, cost, share)
    return cost, share


_LAPACK = ()


def _lapack():
    """numpy's own LAPACK ``dgetrf`` and ``dgetrs`` (of the library whose ``dgesv`` ``np.linalg.solve`` calls) as
    ctypes functions, or None where they are not found (another build of numpy)."""
    global _LAPACK
    if _LAPACK == ():
        _LAPACK = None
        import ctypes
        import glob
        import os

        import numpy.linalg  # noqa: F401 - loads the library first, so that the same one is found below

        for path in _loaded_openblas() or sorted(glob.glob(os.path.join(
                os.path.dirname(os.path.dirname(np.__file__)), "numpy.libs", "libscipy_openblas64_*.so"))):
            lib = ctypes.CDLL(path)
            if hasattr(lib, "scipy_dgetrf_64_") and hasattr(lib, "scipy_dgetrs_64_"):
                ptr = ctypes.c_void_p
                getrf = ctypes.CFUNCTYPE(None, *[ptr] * 6)(ctypes.cast(lib.scipy_dgetrf_64_, ptr).value)
                getrs = ctypes.CFUNCTYPE(None, *[ptr] * 9)(ctypes.cast(lib.scipy_dgetrs_64_, ptr).value)
                _LAPACK = (getrf, getrs)
                break
    return _LAPACK


def _loaded_openblas() -> list[str]:
    """The paths of the ``libscipy_openblas64_`` libraries this process has loaded (Linux), numpy's first."""
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "libscipy_openblas64_" in line}
    except OSError:
        return []
    return sorted(paths, key=lambda p: ("numpy.libs" not in p, p))


class Factored:
    """The LU factors (LAPACK's ``dgetrf``, in numpy's library) of a stack of 6 x 6 matrices, for ``solve``:
    ``np.linalg.solve(A, b)`` is ``dgesv``, which is ``dgetrf`` then ``dgetrs`` (OpenBLAS, for matrices this
    small), so the factors made once per set give each method's solve bit for bit at a third of the cost."""

    def __init__(self, A: np.ndarray) -> None:
        getrf, _ = _lapack()
        n = len(A)
        self.LU = np.empty((n, 6, 6))
        self.ipiv = np.zeros((n, 6), dtype=np.int64)
        self.info = np.zeros(n, dtype=np.int64)
        self.dims = np.array([6], dtype=np.int64)
        _compile()["factor_rows"](getrf, n, A, self.LU, self.dims.ctypes.data, self.LU.ctypes.data,
                                  self.LU.strides[0], self.ipiv.ctypes.data, self.ipiv.strides[0],
                                  self.info.ctypes.data, self.info.strides[0])
        self.ok = bool((self.info == 0).all())  # else numpy's solve raises, as it would have
        for a in (self.LU, self.ipiv):
            a.setflags(write=False)

    @property
    def nbytes(self) -> int:
        return self.LU.nbytes + self.ipiv.nbytes + self.info.nbytes

    def solve(self, b: np.ndarray) -> np.ndarray:
        """``np.linalg.solve(A, b[..., None])[..., 0]`` for b (n, 6)."""
        if np.shape(b) != (len(self.LU), 6):
            raise ValueError(f"b: shape {np.shape(b)}; the rule is ({len(self.LU)}, 6), one per factored matrix")
        _, getrs = _lapack()
        n = len(b)
        x = np.array(b, dtype=float, order="C")
        info = np.zeros(n, dtype=np.int64)
        trans, one = np.frombuffer(b"N", dtype=np.uint8), np.array([1], dtype=np.int64)
        _compile()["solve_rows"](getrs, n, trans.ctypes.data, self.dims.ctypes.data, one.ctypes.data,
                                 self.LU.ctypes.data, self.LU.strides[0], self.ipiv.ctypes.data,
                                 self.ipiv.strides[0], x.ctypes.data, x.strides[0], info.ctypes.data,
                                 info.strides[0])
        return x


def factored(A: np.ndarray) -> Factored | None:
    """``Factored(A)`` for a C-contiguous (n, 6, 6) float64 stack where numpy's LAPACK is found and every
    factorisation succeeds; else None (numpy's solve serves)."""
    if _lapack() is None or not fits(A) or A.shape[1:] != (6, 6) or not len(A):
        return None
    out = Factored(A)
    return out if out.ok else None


def self_test(evaluate) -> str:
    """'' when ``evaluate`` (``metrics.evaluate_arrays``) grades a test piece with the compiled passes
    (``compiled=True``) as with numpy's (``compiled=False``), every column bit for bit, else what differs. The
    answers include exact zeros of both signs, infinities, NaN, huge values and products that overflow."""
    from ldbench import problems
    from ldbench.methods.base import BatchSolution

    pset = problems.get_slice("random", 0, 96, size=96)
    Lt = np.swapaxes(pset.L, 1, 2)
    f = (Lt @ np.linalg.solve(pset.L @ Lt, pset.Y[..., None]))[..., 0]  # answers of L f = Y (the least norm)
    rng = np.random.default_rng(7)
    f[::7] = np.round(f[::7])              # exact zeros, and ties of the products
    f[1::9] *= -0.0                        # negative zeros
    f[2::11, rng.integers(0, 12)] = np.inf
    f[3::13, rng.integers(0, 12)] = np.nan
    f[4::17] *= 1e200
    f[5::19] = -f[5::19, ::-1]
    f[6] = 0.0
    sol = BatchSolution(np.ascontiguousarray(f), np.array(["solved"] * len(pset), dtype=object))
    with np.errstate(all="ignore"):  # the overflows are meant
        want = evaluate(pset, sol, compiled=False)
        got = evaluate(pset, sol, compiled=True)
    for column, a in want.items():
        if not same_bits(a, got[column]):
            return f"column {column} differs from numpy's on the test piece"
    return ""


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal arrays: the same dtype and shape, and for floats NaN in the same places and the same bits
    elsewhere (so +0.0 differs from -0.0)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind != "f":
        return bool((a == b).all())
    nan = np.isnan(a)
    return bool((nan == np.isnan(b)).all() and (a[~nan].view(np.uint64) == b[~nan].view(np.uint64)).all())
