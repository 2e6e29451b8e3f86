"""DAQP and quadprog called through their C entry points, for the reference of many instances at once.

``daqp.solve`` and ``quadprog.solve_qp`` spend most of their time per call in Python (argument parsing,
memoryviews, result objects): about 10 and 25 us on the 12-variable QPs of the reference, several times the
solve itself. Both extension modules export the C function their wrapper calls, ``daqp_quadprog`` and
``qpgen2_``; ``solve_daqp`` and ``solve_quadprog`` call those through ctypes on arrays of a whole batch made
in advance, with exactly the arguments the wrappers pass (the same matrices in the same memory layout, the
wrappers' default settings read from ``daqp.solve``'s own signature), so the answers are the wrappers' bit
for bit. The loops over the instances run in compiled code (numba calls the entry points as first-class
functions) once the same self-test passes with them (``compiled_loops``, on first use); the self-test at import
runs the same calls in a Python loop, which do not wait for numba, and those serve wherever the compiled ones
cannot be trusted.

The struct layouts below are those of the versions in ``VERIFIED``; on any other version, a missing symbol
or a self-test that does not reproduce the wrappers' answers bit for bit on a few small QPs (``available``),
the callers use the wrappers instead (``reason`` says why).
"""

from __future__ import annotations

import ctypes
import inspect
import warnings
from functools import lru_cache

import numpy as np

VERIFIED = {"daqp": ("0.11.0",), "quadprog": ("0.1.14",)}
_DAQP_INF = 1e30


class DAQPProblem(ctypes.Structure):
    """``DAQPProblem`` of daqp's ``types.h``."""

    _fields_ = [("n", ctypes.c_int), ("m", ctypes.c_int), ("ms", ctypes.c_int),
                ("H", ctypes.c_void_p), ("f", ctypes.c_void_p), ("A", ctypes.c_void_p),
                ("bupper", ctypes.c_void_p), ("blower", ctypes.c_void_p), ("sense", ctypes.c_void_p),
                ("break_points", ctypes.c_void_p), ("nh", ctypes.c_int), ("problem_type", ctypes.c_int)]


class DAQPSettings(ctypes.Structure):
    """``DAQPSettings`` of daqp's ``types.h`` (field names as ``daqp.solve``'s keywords)."""

    _fields_ = [("primal_tol", ctypes.c_double), ("dual_tol", ctypes.c_double), ("zero_tol", ctypes.c_double),
                ("pivot_tol", ctypes.c_double), ("progress_tol", ctypes.c_double), ("cycle_tol", ctypes.c_int),
                ("iter_limit", ctypes.c_int), ("fval_bound", ctypes.c_double), ("eps_prox", ctypes.c_double),
                ("eta_prox", ctypes.c_double), ("rho_soft", ctypes.c_double), ("rel_subopt", ctypes.c_double),
                ("abs_subopt", ctypes.c_double), ("sing_tol", ctypes.c_double), ("refactor_tol", ctypes.c_double),
                ("time_limit", ctypes.c_double), ("w_soft", ctypes.c_double), ("eq_reduction", ctypes.c_int),
                ("presolve", ctypes.c_int)]


class DAQPResult(ctypes.Structure):
    """``DAQPResult`` of daqp's ``api.h``."""

    _fields_ = [("x", ctypes.c_void_p), ("lam", ctypes.c_void_p), ("fval", ctypes.c_double),
                ("soft_slack", ctypes.c_double), ("exitflag", ctypes.c_int), ("iter", ctypes.c_int),
                ("nodes", ctypes.c_int), ("solve_time", ctypes.c_double), ("setup_time", ctypes.c_double)]


def _dtype(struct: type[ctypes.Structure]) -> np.dtype:
    """The numpy dtype with ``struct``'s fields at ctypes' offsets (pointers as uint64)."""
    names, formats, offsets = [], [], []
    for name, ctype in struct._fields_:
        names.append(name)
        formats.append(np.uint64 if ctype is ctypes.c_void_p else np.dtype(ctype))
        offsets.append(getattr(struct, name).offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": ctypes.sizeof(struct)})


_PROBLEM, _RESULT = _dtype(DAQPProblem), _dtype(DAQPResult)


def _address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


@lru_cache(maxsize=1)
def _entry_points():
    """(daqp_quadprog, qpgen2_, settings) or a string saying why the wrappers are used instead."""
    from importlib.metadata import version

    import daqp
    import quadprog

    for name in VERIFIED:
        if version(name) not in VERIFIED[name]:
            return f"{name} {version(name)} is not a version whose C structs this module knows"
    try:
        daqp_quadprog = ctypes.CDLL(daqp.__file__).daqp_quadprog
        qpgen2 = ctypes.CDLL(quadprog.__file__).qpgen2_
    except (OSError, AttributeError) as exc:
        return f"C entry point not found: {exc}"
    daqp_quadprog.argtypes, daqp_quadprog.restype = [ctypes.c_void_p] * 3, None
    qpgen2.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p,
                       ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, ctypes.c_int,
                       ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
    qpgen2.restype = ctypes.c_int
    defaults = {k: p.default for k, p in inspect.signature(daqp.solve).parameters.items()}
    settings = DAQPSettings(**{name: defaults[name] for name, _ in DAQPSettings._fields_})
    settings.primal_tol, settings.iter_limit = 1e-12, 10000  # the reference's settings (certificate._solve_daqp)
    return daqp_quadprog, qpgen2, settings


def solve_daqp(H: np.ndarray, A: np.ndarray, upper: np.ndarray, lower: np.ndarray, sense: np.ndarray,
               compiled: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``daqp.solve(H[i], 0, A[i], upper[i], lower[i], sense, primal_tol=1e-12, iter_limit=10000)`` for
    every i: the answers (n, n_x) and the exit flags (n,). H (n, n_x, n_x), A (n, m_a, n_x), upper and
    lower (n, m) (the first m - m_a entries bounds on x) C-contiguous float arrays; sense (m,) intc, the same for every instance (the solver does not
    change it). ``compiled``: loop over the instances in compiled code (``_loops``) or in Python; None: compiled
    where ``compiled_loops`` says they may be."""
    entry = _entry_points()
    daqp_quadprog, settings = entry[0], entry[2]
    n, m_a, nx = A.shape
    m = upper.shape[1]  # the first m - m_a rows are bounds on x (as the wrapper reads bupper, blower)
    for a in (H, A, upper, lower):
        assert a.flags.c_contiguous and a.dtype == np.float64
    assert sense.flags.c_contiguous and sense.dtype == np.intc and sense.shape == (m,)
    zeros = np.zeros(nx)
    x = np.empty((n, nx))
    lam = np.empty((n, m))
    problem = np.zeros(n, _PROBLEM)
    problem["n"], problem["m"], problem["ms"] = nx, m, m - m_a
    problem["H"] = _address(H) + np.arange(n, dtype=np.uint64) * H[0].nbytes if n else 0
    problem["f"] = _address(zeros)
    problem["A"] = _address(A) + np.arange(n, dtype=np.uint64) * A[0].nbytes if n else 0
    problem["bupper"] = _address(upper) + np.arange(n, dtype=np.uint64) * upper[0].nbytes if n else 0
    problem["blower"] = _address(lower) + np.arange(n, dtype=np.uint64) * lower[0].nbytes if n else 0
    problem["sense"] = _address(sense)
    result = np.zeros(n, _RESULT)
    result["x"] = _address(x) + np.arange(n, dtype=np.uint64) * x[0].nbytes if n else 0
    result["lam"] = _address(lam) + np.arange(n, dtype=np.uint64) * lam[0].nbytes if n else 0
    p0, r0, ps, rs, s = _address(problem), _address(result), _PROBLEM.itemsize, _RESULT.itemsize, ctypes.addressof(settings)
    if n and (compiled_loops() if compiled is None else compiled):
        _loops()[0](daqp_quadprog, n, r0, rs, p0, ps, s)
    else:
        for i in range(n):
            daqp_quadprog(r0 + i * rs, p0 + i * ps, s)
    return x, result["exitflag"].copy()


def solve_quadprog(H: np.ndarray, Ct: np.ndarray, b: np.ndarray, meq: int, compiled: bool | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``quadprog.solve_qp(H[i], 0, Ct[i].T, b[i], meq)`` for every i: the answers (n, n_x) and the codes
    (n,) of ``qpgen2_`` (0 solved, 1 inconsistent constraints, 2 H not positive definite). H (n, n_x, n_x)
    symmetric, Ct (n, q, n_x) (row j: the coefficients of ``C^T x >= b``'s row j, as the wrapper's Fortran
    copy of C lays them out), b (n, q); C-contiguous float arrays; ``compiled`` as in ``solve_daqp``."""
    qpgen2 = _entry_points()[1]
    n, q, nx = Ct.shape
    for a in (H, Ct, b):
        assert a.flags.c_contiguous and a.dtype == np.float64
    G = H.copy()              # the solver overwrites G (with the inverse Cholesky factor) and a
    a = np.zeros((n, nx))
    x = np.zeros((n, nx))
    lagr = np.zeros((n, q))
    obj = np.zeros(n)
    iact = np.zeros((n, q), dtype=np.int32)
    nact = np.zeros(n, dtype=np.intc)
    iters = np.zeros((n, 2), dtype=np.int32)
    r = min(nx, q)
    work = np.zeros((n, 2 * nx + 2 * q + r * (r + 5) // 2))
    code = np.empty(n, dtype=np.intc)
    addr = [(_address(v), v[0].nbytes if n else 0) for v in (G, a, x, lagr, obj, Ct, b, iact, nact, iters, work)]
    (g0, gs), (a0, as_), (x0, xs), (l0, ls), (o0, os_), (c0, cs), (b0, bs), (i0, is_), (n0, ns), (t0, ts), (w0, ws) = addr
    if n and (compiled_loops() if compiled is None else compiled):
        _loops()[1](qpgen2, n, nx, q, meq, np.array([g0, a0, x0, l0, o0, c0, b0, i0, n0, t0, w0], dtype=np.int64),
                    np.array([gs, as_, xs, ls, os_, cs, bs, is_, ns, ts, ws], dtype=np.int64), code)
    else:
        for i in range(n):
            code[i] = qpgen2(g0 + i * gs, a0 + i * as_, nx, x0 + i * xs, l0 + i * ls, o0 + i * os_, c0 + i * cs,
                             b0 + i * bs, q, meq, i0 + i * is_, n0 + i * ns, t0 + i * ts, w0 + i * ws, 0)
    return x, code


def _daqp_rows(fn, n, r0, rs, p0, ps, s):  # pragma: no cover - compiled
    for i in range(n):
        fn(r0 + i * rs, p0 + i * ps, s)


def _qpgen2_rows(fn, n, nx, q, meq, start, step, code):  # pragma: no cover - compiled
    for i in range(n):
        a = start + i * step
        code[i] = fn(a[0], a[1], nx, a[2], a[3], a[4], a[5], a[6], q, meq, a[7], a[8], a[9], a[10], 0)


_LOOPS = None


def _loops():
    """``_daqp_rows`` and ``_qpgen2_rows`` compiled (once per machine, then loaded from numba's cache): the
    loops over the instances call the C entry points from compiled code, which saves ctypes' argument
    conversion (about 1 and 3.5 us per instance); the calls and their memory are those of the loops in Python."""
    global _LOOPS
    if _LOOPS is None:
        from numba import njit

        _LOOPS = (njit(cache=True, nogil=True)(_daqp_rows), njit(cache=True, nogil=True)(_qpgen2_rows))
    return _LOOPS


def _self_test(compiled: bool = False) -> str:
    """'' when the direct calls (in a Python loop, or ``compiled``) give the wrappers' answers bit for bit on a
    few small QPs (one of them infeasible, one with an active joint-like row), else what differs."""
    import daqp
    import quadprog

    rng = np.random.default_rng(0)
    n, m = 12, 20
    cases = []
    for k in range(4):  # feasible by construction around f0, but for the last one (|Y| beyond any |L f|)
        w = rng.uniform(0.5, 2.0, n)
        L = rng.standard_normal((6, n))
        f0 = rng.uniform(-0.3, 0.3, n)
        Y = L @ f0 if k < 3 else np.full(6, 1e3)
        G = np.vstack([np.eye(n), rng.standard_normal((m - n, n))])
        half = np.concatenate([np.ones(n), np.full(m - n, 0.5 if k else 0.05)])
        cases.append((w, L, Y, G, G @ f0 - half, G @ f0 + half))
    H = np.ascontiguousarray([np.diag(w) for w, *_ in cases])
    A = np.ascontiguousarray([np.vstack([G[n:], L]) for _, L, _, G, _, _ in cases])
    up = np.ascontiguousarray([np.concatenate([u, Y]) for _, _, Y, _, _, u in cases])
    lo = np.ascontiguousarray([np.concatenate([lo_, Y]) for _, _, Y, _, lo_, _ in cases])
    sense = np.zeros(up.shape[1], dtype=np.intc)
    sense[-6:] = 5
    Ct = np.ascontiguousarray([np.vstack([L, -G, G]) for _, L, _, G, _, _ in cases])
    b = np.ascontiguousarray([np.concatenate([Y, -u, lo_]) for _, _, Y, _, lo_, u in cases])
    xa, flag = solve_daqp(H, A, up, lo, sense, compiled=compiled)
    xb, code = solve_quadprog(H, Ct, b, 6, compiled=compiled)
    for i in range(len(cases)):
        ref_x, _, ref_flag, _ = daqp.solve(H[i], np.zeros(n), A[i], up[i], lo[i], sense, primal_tol=1e-12,
                                           iter_limit=10000)
        if ref_flag != flag[i] or (ref_flag >= 1 and not np.array_equal(ref_x, xa[i])):
            return f"daqp_quadprog differs from daqp.solve on self-test QP {i}"
        try:
            ref = quadprog.solve_qp(H[i], np.zeros(n), np.ascontiguousarray(Ct[i].T), b[i], 6)[0]
        except ValueError:
            ref = None
        if (ref is None) != (code[i] != 0) or (ref is not None and not np.array_equal(ref, xb[i])):
            return f"qpgen2_ differs from quadprog.solve_qp on self-test QP {i}"
    if flag[-1] >= 1 or code[-1] != 1 or (flag[:-1] < 1).any() or (code[:-1] != 0).any():
        return "the self-test QPs did not come out as built (three solved, the last infeasible)"
    return ""


@lru_cache(maxsize=1)
def reason() -> str:
    """'' when ``solve_daqp`` and ``solve_quadprog`` may be used, else why the wrappers are used instead."""
    entry = _entry_points()
    why = entry if isinstance(entry, str) else _self_test()
    if why:
        warnings.warn(f"the reference calls DAQP and quadprog through their Python wrappers (slower, the same "
                      f"answers): {why}", stacklevel=2)
    return why


def available() -> bool:
    return reason() == ""


@lru_cache(maxsize=1)
def compiled_loops() -> bool:
    """Whether the loops over the instances run compiled: numba loads (or compiles) them, and they give the
    self-test's answers bit for bit; else the loops in Python are used, with a warning saying why."""
    try:
        why = _self_test(compiled=True)
    except Exception as exc:  # noqa: BLE001 - numba missing, or it cannot type the calls: the Python loops serve
        why = f"{type(exc).__name__}: {exc}"
    if why:
        warnings.warn(f"the reference loops over DAQP and quadprog in Python (slower, the same answers): {why}",
                      stacklevel=2)
    return not why


def warm_up() -> None:
    """Load (or compile) and check the compiled loops, so that the first batch does not pay for it."""
    if available():
        compiled_loops()


reason()  # at import: the check costs about 20 ms, which must not fall into a method's timed call later
