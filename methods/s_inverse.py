"""``s-inverse``: the paper's S-inverse load distribution (eqs. 9-24).

The object equation ``L f = Y`` (eq. 3) is augmented with ``eps = M f`` (eq. 9) into ``S f = [Y; eps]``,
``S = [L; M]`` (eq. 10), whose inverse ``[Phi Psi]`` (eq. 13) gives ``f = Phi Y + Psi eps`` (eq. 14):
a motion-inducing part and an internal part chosen by the 6-vector ``eps``.

Parameters:

- ``c1`` (0.5): arm 1's share of the load, ``c2 = 1 - c1``, ``0 <= c1 <= 1`` (eq. 21); ``"instance"``
  reads ``p.extra["c1"]``. Used by ``M="proposed"``.
- ``M``: ``"proposed"`` (eq. 20, ``M = [-c2 L1, c1 L2]``), ``"example1"`` (eq. 18, ``M = [0 I]``),
  ``"pinv"`` (``M = N^T`` with N the null-space basis ``[-inv(L1) L2; I]``: for ``eps = 0`` this is the
  Moore-Penrose minimum-norm solution), ``"instance"`` (``p.extra["M"]``), a (6, 12) array, or a callable
  of the problem returning one.
- ``eps`` (zeros): the internal component, a (6,) array, a callable of the problem, or ``"instance"``
  (``p.extra["eps"]``). ``Solution.eps`` is the eps used.

The proposed and example-1 choices use their closed forms with the analytic inverse
``inv(L_i) w = [w_F; w_n + r_i x w_F]`` and no linear solve:
``f1 = inv(L1) (c1 Y - eps), f2 = inv(L2) (c2 Y + eps)`` (eq. 22) and
``f1 = inv(L1) (Y - L2 eps), f2 = eps`` (eq. 19). Both have ``det S = det(M N) = 1`` (eq. 24).

Any other M builds S and solves it by LU. ``info`` carries ``cond_S`` (2-norm condition number) and
``det_MN`` (``det S = det(M N)``, eq. 11 with ``det L1 = 1``). The status is ``failed`` (f is NaN) when

- ``cond(S) > COND_LIMIT = RESIDUAL_LIMIT / (10 * machine eps)`` (about 4.5e5): S is numerically
  singular for the accuracy the suite asks of an answer. As S approaches singularity f grows like
  ``cond(S) |Y|`` and rounding leaves a relative residual of about ``10 * machine eps * cond(S)``
  (measured on the ``m-singular`` sweep ``M(s) = (1 - s) M_proposed + s [I I]``), so beyond this bound no
  answer can be trusted to 1e-9, even where one instance's data happen to round exactly; the verdict
  then depends on cond(S) alone and is monotone along a sweep; or
- the answer's relative residual of ``L f = Y`` (DESIGN section 5) exceeds ``RESIDUAL_LIMIT = 1e-9``
  (a badly scaled S can fail this below the bound).

So a ``solved`` answer always meets ``L f = Y`` to 1e-9, and ``failed`` says why, naming det(M N).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable

import numpy as np

from .base import BatchSolution, Method, MethodError, Solution

M_CHOICES = ("proposed", "example1", "pinv", "instance")
RESIDUAL_LIMIT = 1e-9
COND_LIMIT = RESIDUAL_LIMIT / (10 * np.finfo(float).eps)

_ZERO_EPS = np.zeros(6)
_ZERO_EPS.setflags(write=False)
_SOLVED = "solved"


# --- closed forms on one instance (plain floats: a handful of numpy calls would cost more) -------------

def _lift(r, w):
    """inv(L_i) w = [w_F; w_n + r_i x w_F] for r (3 floats) and w (6 floats)."""
    x, y, z = r
    a, b, c, d, e, g = w
    return [a, b, c, d + (y * c - z * b), e + (z * a - x * c), g + (x * b - y * a)]  # order as in _lift_rows


def proposed_closed_form(p, c1: float, eps=None) -> np.ndarray:
    """f of eqs. 14 and 22: ``f1 = inv(L1) (c1 Y - eps)``, ``f2 = inv(L2) (c2 Y + eps)``."""
    c2 = 1.0 - c1
    Y = p.Y.tolist()
    if eps is None:
        w1 = [c1 * v for v in Y]
        w2 = [c2 * v for v in Y]
    else:
        e = eps.tolist()
        w1 = [c1 * v - u for v, u in zip(Y, e)]
        w2 = [c2 * v + u for v, u in zip(Y, e)]
    return np.array(_lift(p.r1.tolist(), w1) + _lift(p.r2.tolist(), w2))


def example1_closed_form(p, eps=None) -> np.ndarray:
    """f of eqs. 14 and 19: ``f1 = inv(L1) (Y - L2 eps)``, ``f2 = eps``."""
    Y = p.Y.tolist()
    if eps is None:
        return np.array(_lift(p.r1.tolist(), Y) + [0.0] * 6)
    e = eps.tolist()
    x, y, z = p.r2.tolist()
    a, b, c = e[:3]
    # L2 eps = [eps_F; eps_n - r2 x eps_F]
    l2e = [a, b, c, e[3] - (y * c - z * b), e[4] - (z * a - x * c), e[5] - (x * b - y * a)]
    return np.array(_lift(p.r1.tolist(), [v - u for v, u in zip(Y, l2e)]) + e)


# --- closed forms on a whole set, in a (6, n) row layout (each row a contiguous vector of n) ------------

def _lift_rows(rT: np.ndarray, w: np.ndarray) -> None:
    """w <- inv(L_i) w in place, for rows rT (3, n) of r_i and w (6, n)."""
    x, y, z = rT
    a, b, c = w[0], w[1], w[2]
    w[3] += y * c - z * b
    w[4] += z * a - x * c
    w[5] += x * b - y * a


def _drop_rows(rT: np.ndarray, w: np.ndarray) -> None:
    """w <- L_i w in place: [w_F; w_n - r_i x w_F]."""
    x, y, z = rT
    a, b, c = w[0], w[1], w[2]
    w[3] -= y * c - z * b
    w[4] -= z * a - x * c
    w[5] -= x * b - y * a


def proposed_closed_form_batch(ps, c1, epsT=None) -> np.ndarray:
    """Eq. 22 over a ProblemSet; ``c1`` scalar or (n,), ``epsT`` None, (6, 1) or (6, n). Returns (n, 12)."""
    YT = ps.Y.T
    fT = np.empty((12, YT.shape[1]))
    np.multiply(YT, c1, out=fT[:6])
    np.multiply(YT, 1.0 - c1, out=fT[6:])
    if epsT is not None:
        fT[:6] -= epsT
        fT[6:] += epsT
    _lift_rows(ps.r1.T, fT[:6])
    _lift_rows(ps.r2.T, fT[6:])
    return fT.T


def example1_closed_form_batch(ps, epsT=None) -> np.ndarray:
    """Eq. 19 over a ProblemSet. Returns (n, 12)."""
    YT = ps.Y.T
    fT = np.empty((12, YT.shape[1]))
    fT[:6] = YT
    if epsT is None:
        fT[6:] = 0.0
    else:
        fT[6:] = epsT
        l2e = fT[6:].copy()
        _drop_rows(ps.r2.T, l2e)
        fT[:6] -= l2e
    _lift_rows(ps.r1.T, fT[:6])
    return fT.T


def relative_residual(L: np.ndarray, f: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """DESIGN section 5 ``residual`` of ``L f = Y``; L (..., 6, 12), f (..., 12), Y (..., 6)."""
    r = np.abs(np.einsum("...ij,...j->...i", L, f) - Y)
    a = np.abs(Y)
    force = r[..., :3].max(axis=-1) / np.maximum(1.0, a[..., :3].max(axis=-1))
    torque = r[..., 3:].max(axis=-1) / np.maximum(1.0, a[..., 3:].max(axis=-1))
    return np.maximum(force, torque)


# --- the method ----------------------------------------------------------------------------------------

def _extra(p, key: str) -> np.ndarray:
    try:
        return p.extra[key]
    except KeyError:
        raise MethodError(f"s-inverse: {key}='instance' but instance {p.name!r} has no extra[{key!r}]") from None


def _extra_batch(ps, key: str) -> np.ndarray:
    missing = [p.name for p in ps if key not in p.extra]
    if missing:
        raise MethodError(f"s-inverse: {key}='instance' but instance {missing[0]!r} of set {ps.name!r} "
                          f"has no extra[{key!r}]")
    return ps.extra_array(key)


def _eq21_error(c1, where: str = "") -> MethodError:
    return MethodError(f"s-inverse: parameter c1={c1!r}{where} breaks eq. 21 of the paper "
                       f"(c1 + c2 = 1 with 0 <= c1, c2 <= 1, so 0 <= c1 <= 1)")


class SInverse(Method):
    name = "s-inverse"
    summary = "the paper's S-inverse f = Phi Y + Psi eps (eqs. 14, 19, 22); M proposed, example1, pinv or any"
    parameters = {"c1": 0.5, "M": "proposed", "eps": _ZERO_EPS}
    parameter_types = {"c1": (numbers.Real, str), "M": (str, np.ndarray, Callable), "eps": (np.ndarray, str, Callable)}
    capabilities = frozenset({"internal_reference", "batch"})

    def check_parameters(self) -> None:
        c1 = self.params["c1"]
        if isinstance(c1, str):
            if c1 != "instance":
                raise MethodError(f"s-inverse: parameter c1={c1!r} is neither a number in [0, 1] nor 'instance'")
        else:
            if isinstance(c1, bool):
                raise MethodError(f"s-inverse: parameter c1={c1!r} has the wrong type; accepted: a float or 'instance'")
            c1 = float(c1)
            if not 0.0 <= c1 <= 1.0:
                raise _eq21_error(c1)
            self.params["c1"] = c1
        M = self.params["M"]
        if isinstance(M, str):
            if M not in M_CHOICES:
                raise MethodError(f"s-inverse: parameter M={M!r} is unknown; accepted: {', '.join(M_CHOICES)}, "
                                  f"a (6, 12) array or a callable of the problem returning one")
        elif isinstance(M, np.ndarray):
            if M.shape != (6, 12) or not np.isfinite(M).all():
                raise MethodError(f"s-inverse: parameter M has shape {M.shape} or non-finite entries; "
                                  f"the rule is a (6, 12) array of finite numbers")
            M = np.array(M, dtype=float)
            M.setflags(write=False)
            self.params["M"] = M
        eps = self.params["eps"]
        if isinstance(eps, str):
            if eps != "instance":
                raise MethodError(f"s-inverse: parameter eps={eps!r} is unknown; accepted: a (6,) array, "
                                  f"'instance' or a callable of the problem returning a (6,) array")
        elif isinstance(eps, np.ndarray):
            if eps.shape != (6,) or not np.isfinite(eps).all():
                raise MethodError(f"s-inverse: parameter eps has shape {eps.shape} or non-finite entries; "
                                  f"the rule is a (6,) array of finite numbers")
            eps = np.array(eps, dtype=float)
            eps.setflags(write=False)
            self.params["eps"] = eps
        # What solve() dispatches on, decided once.
        self._mode = M if isinstance(M, str) and M in ("proposed", "example1") else "general"
        self._eps_zero = isinstance(eps, np.ndarray) and not eps.any()

    # --- per-instance inputs ---
    def _eps(self, p) -> np.ndarray:
        eps = self.params["eps"]
        if isinstance(eps, np.ndarray):
            return eps
        value = _extra(p, "eps") if isinstance(eps, str) else eps(p)
        value = np.asarray(value, dtype=float)
        if value.shape != (6,):
            raise MethodError(f"s-inverse: eps for instance {p.name!r} has shape {value.shape}; the rule is (6,)")
        return value

    def _c1(self, p) -> float:
        c1 = self.params["c1"]
        if isinstance(c1, float):
            return c1
        value = float(_extra(p, "c1"))
        if not 0.0 <= value <= 1.0:
            raise _eq21_error(value, f" of instance {p.name!r}")
        return value

    def _M(self, p) -> np.ndarray:
        M = self.params["M"]
        if isinstance(M, np.ndarray):
            return M
        if M == "pinv":
            return p.N.T
        value = _extra(p, "M") if M == "instance" else M(p)
        value = np.asarray(value, dtype=float)
        if value.shape != (6, 12):
            raise MethodError(f"s-inverse: M for instance {p.name!r} has shape {value.shape}; the rule is (6, 12)")
        return value

    # --- the contract ---
    def solve(self, p) -> Solution:
        if self._mode == "proposed" and self._eps_zero:
            return Solution(proposed_closed_form(p, self._c1(p)), _SOLVED, self.params["eps"], "", {"det_MN": 1.0})
        eps = self._eps(p)
        if self._mode == "proposed":
            return Solution(proposed_closed_form(p, self._c1(p), eps), _SOLVED, eps, "", {"det_MN": 1.0})
        if self._mode == "example1":
            f = example1_closed_form(p, None if self._eps_zero else eps)
            return Solution(f, _SOLVED, eps, "", {"det_MN": 1.0})
        return self._solve_general(p, self._M(p), eps)

    def _solve_general(self, p, M: np.ndarray, eps: np.ndarray) -> Solution:
        S = np.concatenate([p.L, M])
        sv = np.linalg.svd(S, compute_uv=False)
        cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf
        det = float(np.linalg.det(M @ p.N))
        info = {"cond_S": cond, "det_MN": det}
        if not cond <= COND_LIMIT:
            return Solution(np.full(12, np.nan), "failed", eps, _singular_message(cond, det), info)
        f = np.linalg.solve(S, np.concatenate([p.Y, eps]))
        res = float(relative_residual(p.L, f, p.Y))
        if not res <= RESIDUAL_LIMIT:
            return Solution(np.full(12, np.nan), "failed", eps, _inaccurate_message(res, cond, det), info)
        return Solution(f, _SOLVED, eps, "", info)

    def solve_batch(self, ps) -> BatchSolution:
        n = len(ps)
        if n == 0:
            return BatchSolution(np.zeros((0, 12)), np.zeros(0, dtype=object))
        eps_param = self.params["eps"]
        if isinstance(eps_param, np.ndarray):
            eps = np.broadcast_to(eps_param, (n, 6))
        else:
            eps = np.stack([self._eps(p) for p in ps]) if callable(eps_param) else np.array(_extra_batch(ps, "eps"))
            if eps.shape != (n, 6):
                raise MethodError(f"s-inverse: eps of set {ps.name!r} has shape {eps.shape[1:]}; the rule is (6,)")
        epsT = None if self._eps_zero else (eps_param[:, None] if isinstance(eps_param, np.ndarray) else eps.T)
        if self._mode == "proposed":
            c1 = self.params["c1"]
            if not isinstance(c1, float):
                c1 = self._instance_c1_batch(ps)
            return BatchSolution(proposed_closed_form_batch(ps, c1, epsT), _SOLVED, eps, None, {"det_MN": 1.0})
        if self._mode == "example1":
            return BatchSolution(example1_closed_form_batch(ps, epsT), _SOLVED, eps, None, {"det_MN": 1.0})
        return self._solve_general_batch(ps, eps)

    def _instance_c1_batch(self, ps) -> np.ndarray:
        c1 = np.array(_extra_batch(ps, "c1"), dtype=float).reshape(len(ps))
        bad = np.flatnonzero(~((c1 >= 0.0) & (c1 <= 1.0)))
        if bad.size:
            raise _eq21_error(float(c1[bad[0]]), f" of instance {ps[int(bad[0])].name!r}")
        return c1

    def _solve_general_batch(self, ps, eps: np.ndarray) -> BatchSolution:
        n = len(ps)
        M_param = self.params["M"]
        if isinstance(M_param, np.ndarray):
            M = np.broadcast_to(M_param, (n, 6, 12))
        elif M_param == "pinv":
            M = np.swapaxes(ps.N, 1, 2)
        elif M_param == "instance":
            M = _extra_batch(ps, "M")
        else:
            M = np.stack([self._M(p) for p in ps])
        if M.shape != (n, 6, 12):
            raise MethodError(f"s-inverse: M of set {ps.name!r} has shape {M.shape[1:]}; the rule is (6, 12)")
        S = np.concatenate([ps.L, M], axis=1)
        sv = np.linalg.svd(S, compute_uv=False)
        with np.errstate(divide="ignore"):
            cond = sv[:, 0] / sv[:, -1]  # inf where S is exactly singular
        det = np.linalg.det(M @ ps.N)
        f = np.full((n, 12), np.nan)
        residual = np.full(n, np.nan)
        ok = cond <= COND_LIMIT
        if ok.any():
            b = np.concatenate([ps.Y, eps], axis=1)
            f[ok] = np.linalg.solve(S[ok], b[ok][..., None])[..., 0]
            residual[ok] = relative_residual(ps.L[ok], f[ok], ps.Y[ok])
        accurate = ok & (residual <= RESIDUAL_LIMIT)
        f[~accurate] = np.nan
        status = np.where(accurate, _SOLVED, "failed").astype(object)
        message = np.full(n, "", dtype=object)
        for i in np.flatnonzero(~accurate):
            message[i] = (_singular_message(cond[i], det[i]) if not ok[i]
                          else _inaccurate_message(residual[i], cond[i], det[i]))
        return BatchSolution(f, status, eps, message, {"cond_S": cond, "det_MN": det})


def _singular_message(cond: float, det: float) -> str:
    return (f"S is numerically singular: cond(S) = {cond:.3g} > {COND_LIMIT:.3g}, det(M N) = {det:.3g} "
            f"(eq. 11: S is invertible iff det(M N) != 0)")


def _inaccurate_message(res: float, cond: float, det: float) -> str:
    return (f"S is too ill-conditioned for an accurate answer: residual {res:.3g} > {RESIDUAL_LIMIT:g} "
            f"with cond(S) = {cond:.3g}, det(M N) = {det:.3g} (eq. 11)")


METHODS = [SInverse]
