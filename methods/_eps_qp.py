"""Compiled kernels of ``s-inverse-qp``: a dual active-set QP in the paper's eps-space.

With the proposed M (eq. 20) every wrench that moves the object as required is
``f = Phi Y + Psi eps`` (eqs. 14, 22), ``Phi = [c1 inv(L1); c2 inv(L2)]``, ``Psi = [-inv(L1); inv(L2)]``.
The limit-aware load distribution is then the 6-variable strictly convex QP

    minimise 1/2 (f0 + Psi x)^T W (f0 + Psi x),  f0 = Phi Y,
    subject to lo_j <= c0_j + C_j x <= hi_j  for every constraint row j,

where the rows are the bounds on f (``C = Psi``, ``c0 = f0``) and, with arms, the joint-torque limits
(``C = J_i^T Psi_i``, ``c0 = bias_i + J_i^T f0_i``, ``-tau_max <= . <= tau_max``), or any further rows
``d_lo <= D f <= d_hi`` given on f (``C = D Psi``, ``c0 = D f0``: the joint and contact rows of
``methods.qp_common``, ``solve_rows``). Infinite sides are skipped; a row with ``d_lo == d_hi`` is an
equality that enters the active set like any violated side. ``H = Psi^T W Psi`` is positive definite because Psi has full column rank.

The solver is the dual method of Goldfarb and Idnani (Math. Programming 27, 1983): start at the
unconstrained minimum, repeatedly pick the most violated constraint and move along the primal/dual step
directions until it is active, dropping constraints whose multipliers reach zero on the way. The active
set is kept in the numerically stable form ``J^T N_A = [R; 0]`` with ``J^T H J = I`` (Givens updates).
The method ends at the optimum, or certifies infeasibility when a violated constraint admits neither a
primal step nor a bounded dual step. A warm start adds a previous active set first, drops constraints
with negative multipliers, and continues from that dual-feasible point. The answer is finally recomputed
from a fresh factorisation of the final active set in index order, so it depends only on that set.

Constraint codes are ``2 j + side`` (side 0: lower bound of row j, side 1: upper bound).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

N = 6                 # unknowns: the six components of eps
SOLVED, INFEASIBLE, ITERATION_LIMIT, NOT_CONVEX = 0, 1, 2, 3
STATE_SIZE = 1 + N    # warm-start state: [count, code_1 .. code_6]

FEAS_TOL = 1e-12      # a row is violated when its excess exceeds FEAS_TOL x (|bound| + |c0| + |C||x|)
DEP_TOL = 1e-10       # a new normal is dependent on the active ones when |d2| <= DEP_TOL |d|
MAX_ITER_PER_ROW = 8  # iteration cap: 20 + MAX_ITER_PER_ROW x (number of rows)

# The kernels index a few workspaces directly instead of taking views of them: in this solver's loops a
# view costs two atomic reference-count updates, which dominated the run time.
# Planes of the matrix workspace M (5, N, N): J at the unconstrained start, J, R, Cholesky factor, Hessian.
J0, JJ, RR, LC, HH = 0, 1, 2, 3, 4
# Rows of the vector workspace V (8, N): d = J^T n, primal step z, dual step r, normal n, scratch y,
# linear cost term g, multipliers u, the unknown x (= eps).
DV, ZV, RV, NV, YV, GV, UV, XV = 0, 1, 2, 3, 4, 5, 6, 7
# Rows of the constraint data B (3, m): c0, lower and upper side of each row of C.
C0, LO, HI = 0, 1, 2
# Rows of the input scratch S (6, 12): r1, r2 (first 3), Y (first 6), lower, upper, weights.
SR1, SR2, SY, SLOW, SUP, SW = 0, 1, 2, 3, 4, 5

_kernel = njit(cache=True, error_model="numpy")
_inline = njit(cache=True, error_model="numpy", inline="always")


# --- the problem in eps-space ---------------------------------------------------------------------------

@_inline
def _skew_rows(C, row, sign, S, ri):
    """sign * skew(r_i) into rows row..row+2, columns 0..2 of C."""
    x, y, z = S[ri, 0], S[ri, 1], S[ri, 2]
    C[row + 0, 1] = -sign * z
    C[row + 0, 2] = sign * y
    C[row + 1, 0] = sign * z
    C[row + 1, 2] = -sign * x
    C[row + 2, 0] = -sign * y
    C[row + 2, 1] = sign * x


@_inline
def _motion_part(B, base, ci, S, ri):
    """c_i inv(L_i) Y = c_i [Y_F; skew(r_i) Y_F + Y_n] into c0 (eq. 22)."""
    rx, ry, rz = S[ri, 0], S[ri, 1], S[ri, 2]
    fx, fy, fz = S[SY, 0], S[SY, 1], S[SY, 2]
    B[C0, base + 0] = ci * fx
    B[C0, base + 1] = ci * fy
    B[C0, base + 2] = ci * fz
    B[C0, base + 3] = ci * (ry * fz - rz * fy + S[SY, 3])
    B[C0, base + 4] = ci * (rz * fx - rx * fz + S[SY, 4])
    B[C0, base + 5] = ci * (rx * fy - ry * fx + S[SY, 5])


@_inline
def _load_box(S, c1, C, B, M, V):
    """The 12 bound rows: C = Psi, c0 = f0 = Phi Y (eq. 22), and the cost H = Psi^T W Psi, g = Psi^T W f0."""
    for j in range(12):
        for a in range(N):
            C[j, a] = 0.0
        B[LO, j] = S[SLOW, j]
        B[HI, j] = S[SUP, j]
    for k in range(3):
        C[k, k] = -1.0
        C[3 + k, 3 + k] = -1.0
        C[6 + k, k] = 1.0
        C[9 + k, 3 + k] = 1.0
    # rows 3..5 of -inv(L1) are -[skew(r1), I]; rows 9..11 of inv(L2) are [skew(r2), I]
    _skew_rows(C, 3, -1.0, S, SR1)
    _skew_rows(C, 9, 1.0, S, SR2)
    _motion_part(B, 0, c1, S, SR1)
    _motion_part(B, 6, 1.0 - c1, S, SR2)
    for a in range(N):
        V[GV, a] = 0.0
        for b in range(N):
            M[HH, a, b] = 0.0
    for j in range(12):
        wj = S[SW, j]
        for a in range(N):
            ca = wj * C[j, a]
            if ca != 0.0:
                V[GV, a] += ca * B[C0, j]
                for b in range(N):
                    M[HH, a, b] += ca * C[j, b]


@_inline
def _load_torque_rows(C, B, J1, J2, bias1, bias2, tau1, tau2):
    """Rows 12.. : tau_i = bias_i + J_i^T (f0_i + Psi_i x) within -/+tau_max_i, for both arms."""
    n1 = J1.shape[1]
    for arm in range(2):
        Ja = J1 if arm == 0 else J2
        bias = bias1 if arm == 0 else bias2
        tau = tau1 if arm == 0 else tau2
        base = 12 if arm == 0 else 12 + n1
        off = 6 * arm
        for k in range(Ja.shape[1]):
            row = base + k
            s = bias[k]
            for i in range(6):
                s += Ja[i, k] * B[C0, off + i]
            B[C0, row] = s
            B[LO, row] = -tau[k]
            B[HI, row] = tau[k]
            for a in range(N):
                s = 0.0
                for i in range(6):
                    s += Ja[i, k] * C[off + i, a]
                C[row, a] = s


@_inline
def _load_rows(C, B, D, d_lo, d_hi):
    """Rows 12.. : d_lo <= D (f0 + Psi x) <= d_hi for rows D (k, 12) given on f."""
    for k in range(D.shape[0]):
        row = 12 + k
        s = 0.0
        for j in range(12):
            s += D[k, j] * B[C0, j]
        B[C0, row] = s
        B[LO, row] = d_lo[k]
        B[HI, row] = d_hi[k]
        for a in range(N):
            s = 0.0
            for j in range(12):
                s += D[k, j] * C[j, a]
            C[row, a] = s


# --- dense kernels on the workspaces ------------------------------------------------------------------

@_inline
def _cholesky(M):
    """H = L L^T into plane LC; False if H is not positive definite."""
    for i in range(N):
        for k in range(i + 1):
            s = M[HH, i, k]
            for p in range(k):
                s -= M[LC, i, p] * M[LC, k, p]
            if i == k:
                if not s > 0.0:
                    return False
                M[LC, i, i] = math.sqrt(s)
            else:
                M[LC, i, k] = s / M[LC, k, k]
    return True


@_inline
def _unconstrained(M, V):
    """x = -H^-1 g by the two triangular solves with L."""
    for i in range(N):
        s = -V[GV, i]
        for p in range(i):
            s -= M[LC, i, p] * V[YV, p]
        V[YV, i] = s / M[LC, i, i]
    for i in range(N - 1, -1, -1):
        s = V[YV, i]
        for p in range(i + 1, N):
            s -= M[LC, p, i] * V[XV, p]
        V[XV, i] = s / M[LC, i, i]


@_inline
def _start_factorisation(M):
    """J0 = inv(L)^T (so J0^T H J0 = I), J = J0, R = 0: the factorisation of the empty active set."""
    for k in range(N):
        for i in range(N):
            M[J0, k, i] = 0.0
        for i in range(k, N):
            s = 1.0 if i == k else 0.0
            for p in range(k, i):
                s -= M[LC, i, p] * M[J0, k, p]
            M[J0, k, i] = s / M[LC, i, i]
    _reset_factorisation(M)


@_inline
def _reset_factorisation(M):
    for a in range(N):
        for b in range(N):
            M[JJ, a, b] = M[J0, a, b]
            M[RR, a, b] = 0.0


@_inline
def _normal(C, code, V):
    """The normal n of constraint ``code`` (n^T x >= b) into row NV."""
    j = code >> 1
    sign = -1.0 if (code & 1) == 1 else 1.0
    for a in range(N):
        V[NV, a] = sign * C[j, a]


@_inline
def _rhs(B, code):
    """b of the active constraint n^T x = b."""
    j = code >> 1
    if (code & 1) == 1:
        return B[C0, j] - B[HI, j]
    return B[LO, j] - B[C0, j]


@_inline
def _project(M, V, q):
    """d = J^T n; returns (|d|^2, |d2|^2) with d2 = d[q:]."""
    full = 0.0
    tail = 0.0
    for k in range(N):
        s = 0.0
        for row in range(N):
            s += M[JJ, row, k] * V[NV, row]
        V[DV, k] = s
        full += s * s
        if k >= q:
            tail += s * s
    return full, tail


@_inline
def _add(M, V, q):
    """Append the normal with d = J^T n as column q of R (Givens rotations on columns q.. of J)."""
    for i in range(N - 1, q, -1):
        b = V[DV, i]
        if b == 0.0:
            continue
        a = V[DV, i - 1]
        h = math.sqrt(a * a + b * b)
        c, s = a / h, b / h
        V[DV, i - 1] = h
        V[DV, i] = 0.0
        for row in range(N):
            t1, t2 = M[JJ, row, i - 1], M[JJ, row, i]
            M[JJ, row, i - 1] = c * t1 + s * t2
            M[JJ, row, i] = c * t2 - s * t1
    for i in range(q + 1):
        M[RR, i, q] = V[DV, i]


@_inline
def _drop(M, V, I, l, q):
    """Remove active constraint number l of q; restore R upper triangular (Givens on rows, columns of J)."""
    for k in range(l, q - 1):
        for i in range(k + 2):
            M[RR, i, k] = M[RR, i, k + 1]
        V[UV, k] = V[UV, k + 1]
        I[k] = I[k + 1]
    for k in range(l, q - 1):
        a, b = M[RR, k, k], M[RR, k + 1, k]
        if b == 0.0:
            continue
        h = math.sqrt(a * a + b * b)
        c, s = a / h, b / h
        M[RR, k, k] = h
        M[RR, k + 1, k] = 0.0
        for col in range(k + 1, q - 1):
            t1, t2 = M[RR, k, col], M[RR, k + 1, col]
            M[RR, k, col] = c * t1 + s * t2
            M[RR, k + 1, col] = c * t2 - s * t1
        for row in range(N):
            t1, t2 = M[JJ, row, k], M[JJ, row, k + 1]
            M[JJ, row, k] = c * t1 + s * t2
            M[JJ, row, k + 1] = c * t2 - s * t1
    for i in range(N):
        M[RR, i, q - 1] = 0.0


@_inline
def _point(M, V, B, I, q):
    """The minimiser on the active set as equalities and its multipliers:
    x = J [R^-T b; -J2^T g], u = R^-1 (y1 + J1^T g)."""
    for k in range(q):
        s = _rhs(B, I[k])
        for i in range(k):
            s -= M[RR, i, k] * V[YV, i]
        V[YV, k] = s / M[RR, k, k]
    for k in range(q, N):
        s = 0.0
        for row in range(N):
            s -= M[JJ, row, k] * V[GV, row]
        V[YV, k] = s
    for row in range(N):
        s = 0.0
        for k in range(N):
            s += M[JJ, row, k] * V[YV, k]
        V[XV, row] = s
    for k in range(q - 1, -1, -1):
        s = V[YV, k]
        for row in range(N):
            s += M[JJ, row, k] * V[GV, row]
        for i in range(k + 1, q):
            s -= M[RR, k, i] * V[UV, i]
        V[UV, k] = s / M[RR, k, k]


@_inline
def _try_add(M, V, C, code, q):
    """Add constraint ``code`` if its normal is independent of the active ones; returns the new q."""
    _normal(C, code, V)
    full, tail = _project(M, V, q)
    if full == 0.0 or tail <= DEP_TOL * DEP_TOL * full:
        return q
    _add(M, V, q)
    return q + 1


@_inline
def _sort_codes(I, q):
    for i in range(1, q):
        v = I[i]
        k = i - 1
        while k >= 0 and I[k] > v:
            I[k + 1] = I[k]
            k -= 1
        I[k + 1] = v


# --- the dual active-set method -----------------------------------------------------------------------

@_kernel
def _solve_qp(M, V, C, B, I, state):
    """Goldfarb-Idnani on min 1/2 x^T H x + g^T x s.t. lo <= c0 + C x <= hi (H in M, g and x in V, the rows
    in C and B; an infinite side is never violated). I holds the active codes (first N) and a flag per row.
    ``state`` holds the warm-start active set on entry and the final one on exit.
    Returns (status, iterations); V[XV] is the optimum when the status is SOLVED."""
    m = C.shape[0]
    if not _cholesky(M):
        state[0] = 0
        return NOT_CONVEX, 0
    for j in range(m):
        I[N + j] = 0
    q = 0
    factored = False
    warm = min(state[0], N)
    if warm > 0:
        # warm start: the previous active set as equalities, then drop negative multipliers
        _start_factorisation(M)
        factored = True
        for k in range(warm):
            code = state[1 + k]
            j = code >> 1
            if code < 0 or j >= m or I[N + j] != 0:
                continue
            upper_side = (code & 1) == 1
            if (upper_side and not B[HI, j] < np.inf) or (not upper_side and not B[LO, j] > -np.inf):
                continue
            q_new = _try_add(M, V, C, code, q)
            if q_new > q:
                I[q] = code
                I[N + j] = 1
                q = q_new
        _point(M, V, B, I, q)
        while q > 0:
            worst, l = 0.0, -1
            for k in range(q):
                if V[UV, k] < worst:
                    worst, l = V[UV, k], k
            if l < 0:
                break
            I[N + (I[l] >> 1)] = 0
            _drop(M, V, I, l, q)
            q -= 1
            _point(M, V, B, I, q)
    else:
        _unconstrained(M, V)

    iterations = 0
    max_iter = 20 + MAX_ITER_PER_ROW * m
    status = SOLVED
    while True:
        # the most violated constraint (lowest index on ties)
        p, best, s_p = -1, 0.0, 0.0
        for j in range(m):
            if I[N + j] != 0:
                continue
            v = B[C0, j]
            scale = abs(v)
            for a in range(N):
                t = C[j, a] * V[XV, a]
                v += t
                scale += abs(t)
            lj, hj = B[LO, j], B[HI, j]
            excess = lj - v
            if excess > best and excess > FEAS_TOL * (scale + abs(lj)):
                p, best, s_p = 2 * j, excess, -excess
            excess = v - hj
            if excess > best and excess > FEAS_TOL * (scale + abs(hj)):
                p, best, s_p = 2 * j + 1, excess, -excess
        if p < 0:
            break
        if not factored:
            _start_factorisation(M)
            factored = True
        _normal(C, p, V)
        u_p = 0.0
        while True:
            iterations += 1
            if iterations > max_iter:
                status = ITERATION_LIMIT
                break
            full, tail = _project(M, V, q)
            dependent = tail <= DEP_TOL * DEP_TOL * full
            # r = R^-1 d1 (minus the dual step direction) and the largest dual step t1 keeping u >= 0
            t1, l = np.inf, -1
            for k in range(q - 1, -1, -1):
                s = V[DV, k]
                for i in range(k + 1, q):
                    s -= M[RR, k, i] * V[RV, i]
                rk = s / M[RR, k, k]
                V[RV, k] = rk
                if rk > 0.0:
                    ratio = V[UV, k] / rk
                    if ratio <= t1:
                        t1, l = ratio, k
            t2 = np.inf if dependent else -s_p / tail
            if t1 == np.inf and t2 == np.inf:
                status = INFEASIBLE
                break
            if t2 == np.inf:
                # a pure dual step: the new normal is a combination of active ones; one of them leaves
                for k in range(q):
                    V[UV, k] = max(V[UV, k] - t1 * V[RV, k], 0.0)
                u_p += t1
                I[N + (I[l] >> 1)] = 0
                _drop(M, V, I, l, q)
                q -= 1
                continue
            t = min(t1, t2)
            # primal step along z = J2 d2
            for a in range(N):
                s = 0.0
                for k in range(q, N):
                    s += M[JJ, a, k] * V[DV, k]
                V[XV, a] += t * s
            for k in range(q):
                V[UV, k] = max(V[UV, k] - t * V[RV, k], 0.0)
            u_p += t
            if t2 <= t1:
                _add(M, V, q)
                I[q] = p
                V[UV, q] = u_p
                I[N + (p >> 1)] = 1
                q += 1
                break
            I[N + (I[l] >> 1)] = 0
            _drop(M, V, I, l, q)
            q -= 1
            s_p += t * tail
        if status != SOLVED:
            break

    if status != SOLVED:
        state[0] = 0
        return status, iterations
    if factored:
        # recompute the answer from a fresh factorisation of the final active set in index order, so that
        # it depends on that set only (not on the warm start or the path taken)
        _sort_codes(I, q)
        _reset_factorisation(M)
        q_fresh = 0
        for k in range(q):
            code = I[k]
            q_new = _try_add(M, V, C, code, q_fresh)
            if q_new > q_fresh:
                I[q_fresh] = code
                q_fresh = q_new
        q = q_fresh
        if q > 0:
            _point(M, V, B, I, q)
        else:
            _unconstrained(M, V)
    state[0] = q
    for k in range(q):
        state[1 + k] = I[k]
    return status, iterations


# --- entry points -------------------------------------------------------------------------------------
# A per-call kernel writes f and eps into the arrays it is given and returns status + 4 x iterations (one
# int keeps the call cheap from Python); a batched kernel fills per-instance arrays.

@_inline
def _workspaces(m):
    return (np.empty((5, N, N)), np.empty((8, N)), np.empty((m, N)), np.empty((3, m)),
            np.empty(N + m, dtype=np.int64), np.empty((6, 12)))


@_inline
def _inputs(S, r1, r2, Y, lower, upper, w):
    for i in range(3):
        S[SR1, i] = r1[i]
        S[SR2, i] = r2[i]
    for i in range(6):
        S[SY, i] = Y[i]
    for j in range(12):
        S[SLOW, j] = lower[j]
        S[SUP, j] = upper[j]
        S[SW, j] = w[j]


@_inline
def _batch_inputs(S, k, r1, r2, Y, lower, upper, w):
    for i in range(3):
        S[SR1, i] = r1[k, i]
        S[SR2, i] = r2[k, i]
    for i in range(6):
        S[SY, i] = Y[k, i]
    for j in range(12):
        S[SLOW, j] = lower[k, j]
        S[SUP, j] = upper[k, j]
        S[SW, j] = w[k, j]


@_inline
def _wrench(C, B, V, j):
    """f_j = (Phi Y + Psi eps)_j (eq. 14)."""
    s = B[C0, j]
    for a in range(N):
        s += C[j, a] * V[XV, a]
    return s


@_kernel
def solve_box(r1, r2, Y, lower, upper, w, c1, state, f, eps):
    """One instance with bounds on f only."""
    M, V, C, B, I, S = _workspaces(12)
    _inputs(S, r1, r2, Y, lower, upper, w)
    _load_box(S, c1, C, B, M, V)
    status, iterations = _solve_qp(M, V, C, B, I, state)
    for j in range(12):
        f[j] = _wrench(C, B, V, j)
    for a in range(N):
        eps[a] = V[XV, a]
    return status + 4 * iterations


@_kernel
def solve_arms(r1, r2, Y, lower, upper, w, c1, J1, J2, bias1, bias2, tau1, tau2, state, f, eps):
    """One instance with bounds on f and joint-torque limits |bias_i + J_i^T f_i| <= tau_max_i."""
    M, V, C, B, I, S = _workspaces(12 + J1.shape[1] + J2.shape[1])
    _inputs(S, r1, r2, Y, lower, upper, w)
    _load_box(S, c1, C, B, M, V)
    _load_torque_rows(C, B, J1, J2, bias1, bias2, tau1, tau2)
    status, iterations = _solve_qp(M, V, C, B, I, state)
    for j in range(12):
        f[j] = _wrench(C, B, V, j)
    for a in range(N):
        eps[a] = V[XV, a]
    return status + 4 * iterations


@_kernel
def solve_box_batch(r1, r2, Y, lower, upper, w, c1, starts, f, eps, status, iterations):
    """Every instance of a set (row k of each input); ``starts[k]`` resets the warm start."""
    M, V, C, B, I, S = _workspaces(12)
    state = np.zeros(STATE_SIZE, dtype=np.int64)
    for k in range(r1.shape[0]):
        if starts[k]:
            state[0] = 0
        _batch_inputs(S, k, r1, r2, Y, lower, upper, w)
        _load_box(S, c1[k], C, B, M, V)
        status[k], iterations[k] = _solve_qp(M, V, C, B, I, state)
        for j in range(12):
            f[k, j] = _wrench(C, B, V, j)
        for a in range(N):
            eps[k, a] = V[XV, a]


@_kernel
def solve_arms_batch(r1, r2, Y, lower, upper, w, c1, J1, J2, bias1, bias2, tau1, tau2, starts,
                     f, eps, status, iterations):
    """The batched form of ``solve_arms`` (every instance's arms of one shape)."""
    M, V, C, B, I, S = _workspaces(12 + J1.shape[2] + J2.shape[2])
    state = np.zeros(STATE_SIZE, dtype=np.int64)
    for k in range(r1.shape[0]):
        if starts[k]:
            state[0] = 0
        _batch_inputs(S, k, r1, r2, Y, lower, upper, w)
        _load_box(S, c1[k], C, B, M, V)
        _load_torque_rows(C, B, J1[k], J2[k], bias1[k], bias2[k], tau1[k], tau2[k])
        status[k], iterations[k] = _solve_qp(M, V, C, B, I, state)
        for j in range(12):
            f[k, j] = _wrench(C, B, V, j)
        for a in range(N):
            eps[k, a] = V[XV, a]


@_kernel
def solve_rows(r1, r2, Y, lower, upper, w, c1, D, d_lo, d_hi, state, f, eps):
    """One instance with bounds on f and the further rows ``d_lo <= D f <= d_hi`` (joint-torque and contact
    rows, already written on f)."""
    M, V, C, B, I, S = _workspaces(12 + D.shape[0])
    _inputs(S, r1, r2, Y, lower, upper, w)
    _load_box(S, c1, C, B, M, V)
    _load_rows(C, B, D, d_lo, d_hi)
    status, iterations = _solve_qp(M, V, C, B, I, state)
    for j in range(12):
        f[j] = _wrench(C, B, V, j)
    for a in range(N):
        eps[a] = V[XV, a]
    return status + 4 * iterations


@_kernel
def solve_rows_batch(r1, r2, Y, lower, upper, w, c1, D, d_lo, d_hi, starts, f, eps, status, iterations):
    """The batched form of ``solve_rows`` (every instance with the same number of rows, D (n, k, 12))."""
    M, V, C, B, I, S = _workspaces(12 + D.shape[1])
    state = np.zeros(STATE_SIZE, dtype=np.int64)
    for k in range(r1.shape[0]):
        if starts[k]:
            state[0] = 0
        _batch_inputs(S, k, r1, r2, Y, lower, upper, w)
        _load_box(S, c1[k], C, B, M, V)
        _load_rows(C, B, D[k], d_lo[k], d_hi[k])
        status[k], iterations[k] = _solve_qp(M, V, C, B, I, state)
        for j in range(12):
            f[k, j] = _wrench(C, B, V, j)
        for a in range(N):
            eps[k, a] = V[XV, a]


STATUS_LABELS = np.array(["solved", "infeasible", "failed", "failed"], dtype=object)  # by status code


def batch_solution(ps, f, eps, status, info: dict, messages: dict, least_violation=None):
    """The answers of a batched kernel (``status`` codes as above) as a ``BatchSolution``: NaN answers where
    unsolved, ``messages[code]`` for each code but ``SOLVED``, and with ``least_violation`` (a function of
    an instance) that wrench on each infeasible instance, its message saying so."""
    from .base import BatchSolution

    unsolved = status != SOLVED
    if not unsolved.any():
        return BatchSolution(f, "solved", eps, None, info)
    f[unsolved] = np.nan
    eps[unsolved] = np.nan
    message = np.empty(len(status), dtype=object)
    message[:] = ""
    for code, text in messages.items():
        message[status == code] = text
    if least_violation is not None:
        for i in np.flatnonzero(status == INFEASIBLE):
            f[i] = least_violation(ps[int(i)])
            message[i] = messages[INFEASIBLE] + "; f is the least-violation wrench"
    return BatchSolution(f, STATUS_LABELS[status], eps, message, info)
