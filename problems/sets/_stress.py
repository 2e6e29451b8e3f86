"""Helpers shared by the singularity and stress sets.

Sweeps must give bit-identical instances on every machine, so the grid points are computed in decimal
arithmetic (software, the same everywhere) instead of the platform's ``pow``, and quantities that decide a
claim (an exact optimum, a determinant) are computed in exact rational arithmetic from the instance's
floating-point data and rounded once. Values that only a LAPACK routine can give (a 2-norm condition
number) are rounded to ``DIAGNOSTIC_DIGITS`` significant digits, so that last-bit differences between BLAS
builds do not reach the stored instance.
"""

from __future__ import annotations

import math
from decimal import Context, Decimal
from fractions import Fraction
from typing import Sequence

import numpy as np

from ..instance import ProblemError

DIAGNOSTIC_DIGITS = 10
_DECIMAL = Context(prec=40)


def log_point_count(start_exp: int, stop_exp: int, per_decade: int) -> int:
    """How many points ``log_points`` gives, computed without making them."""
    if per_decade < 1:
        raise ProblemError(f"per_decade: {per_decade!r} breaks the rule per_decade >= 1")
    return abs(stop_exp - start_exp) * per_decade + 1


def log_points(start_exp: int, stop_exp: int, per_decade: int) -> np.ndarray:
    """``10 ** e`` for e from ``start_exp`` to ``stop_exp`` (inclusive) in steps of ``1 / per_decade``.

    Decades are exact (``1e-3`` is the double nearest to 10^-3); the points between them come from decimal
    arithmetic, so the grid is the same on every machine.
    """
    if per_decade < 1:
        raise ProblemError(f"per_decade: {per_decade!r} breaks the rule per_decade >= 1")
    count = abs(stop_exp - start_exp) * per_decade
    step = 1 if stop_exp >= start_exp else -1
    values = []
    for k in range(count + 1):
        e = Fraction(start_exp) + Fraction(step * k, per_decade)
        if e.denominator == 1:
            values.append(float(f"1e{e.numerator}"))
        else:
            x = _DECIMAL.power(Decimal(10), _DECIMAL.divide(Decimal(e.numerator), Decimal(e.denominator)))
            values.append(float(x))
    return np.array(values)


def round_significant(x: float, digits: int = DIAGNOSTIC_DIGITS) -> float:
    """``x`` rounded to ``digits`` significant decimal digits (inf and 0 pass through)."""
    if not math.isfinite(x) or x == 0.0:
        return float(x)
    return float(f"{x:.{digits - 1}e}")


def exact(a) -> list:
    """A float array as nested lists of exact ``Fraction`` values (floats are dyadic rationals)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 0:
        return Fraction(float(a))
    return [exact(row) for row in a]


def exact_solve(A: Sequence[Sequence[Fraction]], B: Sequence[Sequence[Fraction]]) -> list | None:
    """Solve ``A X = B`` exactly (Gauss-Jordan on ``Fraction``); ``None`` when A is singular.

    ``A`` is n x n, ``B`` n x k (lists of lists); returns X as n x k lists of ``Fraction``.
    """
    n = len(A)
    rows = [list(A[i]) + list(B[i]) for i in range(n)]
    for col in range(n):
        pivot = next((r for r in range(col, n) if rows[r][col] != 0), None)
        if pivot is None:
            return None
        rows[col], rows[pivot] = rows[pivot], rows[col]
        head = rows[col]
        inv = 1 / head[col]
        head = rows[col] = [v * inv for v in head]
        for r in range(n):
            factor = rows[r][col]
            if r != col and factor != 0:
                rows[r] = [v - factor * h for v, h in zip(rows[r], head)]
    return [row[n:] for row in rows]


def exact_det(A: Sequence[Sequence[Fraction]]) -> Fraction:
    """The exact determinant of a square matrix of ``Fraction`` (fraction-exact elimination)."""
    rows = [list(r) for r in A]
    n = len(rows)
    det = Fraction(1)
    for col in range(n):
        pivot = next((r for r in range(col, n) if rows[r][col] != 0), None)
        if pivot is None:
            return Fraction(0)
        if pivot != col:
            rows[col], rows[pivot] = rows[pivot], rows[col]
            det = -det
        head = rows[col]
        det *= head[col]
        for r in range(col + 1, n):
            factor = rows[r][col] / head[col]
            if factor != 0:
                rows[r] = [v - factor * h for v, h in zip(rows[r], head)]
    return det


def exact_matmul(A, B) -> list:
    """Exact product of two nested lists of ``Fraction``."""
    cols = list(zip(*B))
    return [[sum((a * b for a, b in zip(row, col)), Fraction(0)) for col in cols] for row in A]


def to_float(A) -> np.ndarray:
    """Nested lists of ``Fraction`` to a float array, each entry correctly rounded."""
    return np.array([[float(v) for v in row] for row in A])
