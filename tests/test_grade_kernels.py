"""The compiled per-row passes of grading (``bench.grade.grade_kernels``) give numpy's columns bit for bit: on
every default set with the answers of several methods and hand-made edge cases, on drawn answers (hypothesis),
and their self-test fails for a kernel that adds in another order."""

import platform
import sys
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ldbench import methods, problems
from ldbench.bench.grade import grade_kernels, metrics, reference, reference_batch
from ldbench.methods import BatchSolution

from test_metrics_exact import METHODS, edge_answers, same_bits, synthetic_reference


def both_ways(pset, sol, ref, method):
    want = metrics.evaluate_arrays(pset, sol, ref, method, compiled=False)
    got = metrics.evaluate_arrays(pset, sol, ref, method, compiled=True)
    return [c for c in metrics.METRIC_COLUMNS if not same_bits(got[c], want[c])]


def c_order(sol):
    return BatchSolution(np.ascontiguousarray(sol.f), np.asarray(sol.status, dtype=object), sol.eps, sol.message)


# numpy's einsum adds in two lanes without FMA on the x86-64 baseline its wheels are built for; elsewhere (NEON
# fuses the products) the self-test is meant to fail and numpy's passes serve, so the comparisons are skipped.
X86 = platform.machine().lower() in ("x86_64", "amd64")
needs_x86 = pytest.mark.skipif(not X86, reason="the kernels reproduce numpy's x86-64 loops; elsewhere numpy serves")


@needs_x86
def test_the_kernels_pass_their_self_test_on_this_machine():
    assert metrics.kernels_self_test() == ""
    assert metrics.kernels_ready() and metrics.kernels_reason() == ""
    assert reference_batch._residuals_self_test() == "" and reference_batch.residuals_ready()


@needs_x86
@pytest.mark.parametrize("name", problems.default_sets())
def test_compiled_grading_keeps_every_bit_on_every_default_set(name, monkeypatch):
    pset = problems.get_set(name)
    if len(pset) > 200:
        pset = pset[np.linspace(0, len(pset) - 1, 200).astype(int)]
    answers = [(methods.get(m), c_order(methods.get(m).solve_batch(pset))) for m in METHODS]
    answers.append((methods.get("pinv"), c_order(edge_answers(pset, answers[0][1].f))))
    used = set()
    for kernel in ("wrench_rows", "internal_rows", "cost_share"):
        real = getattr(grade_kernels, kernel)
        monkeypatch.setattr(grade_kernels, kernel, lambda *a, real=real, kernel=kernel: used.add(kernel) or real(*a))
    real_solve = grade_kernels.Factored.solve
    monkeypatch.setattr(grade_kernels.Factored, "solve", lambda self, b: used.add("factored") or real_solve(self, b))
    for method, sol in answers:
        for ref in (synthetic_reference(pset, answers[1][1].f), None):
            with np.errstate(all="ignore"):
                bad = both_ways(pset, sol, ref, method)
            assert not bad, f"{name}, {method.name}, reference={ref is not None}: {bad}"
    assert used == {"wrench_rows", "internal_rows", "cost_share", "factored"}, f"not every kernel was used: {used}"


_SET = problems.get_slice("random", 0, 16, size=16)
_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.sampled_from([0.0, -0.0, 1.0, -1.0, 5e-324, 1e308]),
                    st.floats(-1e3, 1e3))


@needs_x86
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(_VALUES, min_size=16 * 12, max_size=16 * 12))
def test_compiled_grading_keeps_every_bit_on_drawn_answers(values):
    f = np.array(values, dtype=float).reshape(16, 12)
    sol = BatchSolution(f, np.array(["solved"] * 16, dtype=object))
    with np.errstate(all="ignore"):
        assert both_ways(_SET, sol, synthetic_reference(_SET, f), methods.get("s-inverse-qp")) == []


def _sequential_cost_share(weights, f, w1, Y, yf2, shared, cost, share):
    """The cost and share added term after term from the first: the sum numpy's einsum does not do."""
    for n in range(len(f)):
        cost[n] = 0.5 * sum(float(weights[n, k] * f[n, k] * f[n, k]) for k in range(12))
        s = w1[n, 0] * Y[n, 0] + w1[n, 1] * Y[n, 1] + w1[n, 2] * Y[n, 2]
        share[n] = s / yf2[n] if shared[n] else np.nan


def test_a_kernel_that_adds_in_another_order_fails_the_self_test(monkeypatch):
    kernels = dict(grade_kernels._compile())
    kernels["cost_share"] = _sequential_cost_share
    monkeypatch.setattr(grade_kernels, "_KERNELS", kernels)
    why = metrics.kernels_self_test()
    assert why.startswith("column ") and ("cost" in why or "share1" in why), why


needs_lapack = pytest.mark.skipif(grade_kernels._lapack() is None and not (X86 and sys.platform == "linux"),
                                  reason="numpy's own LAPACK is not scipy-openblas64 here (numpy's solve serves)")


@needs_lapack
def test_solves_from_factors_made_once_are_numpys_solves_bit_for_bit():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((500, 6, 6))
    A[::3] = A[::3] @ np.swapaxes(A[::3], 1, 2) + 1e-9 * np.eye(6)      # ill-conditioned, symmetric
    A[1::3] *= np.logspace(-8, 8, 6)                                      # badly scaled columns
    A = np.ascontiguousarray(A)
    lu = grade_kernels.factored(A)
    assert lu is not None, "numpy's LAPACK (dgetrf, dgetrs) was not found"
    for b in (rng.standard_normal((500, 6)), rng.standard_normal((500, 6)) * 1e150):
        want = np.linalg.solve(A, b[..., None])[..., 0]
        assert same_bits(lu.solve(b), want)


@needs_lapack
def test_a_singular_matrix_is_left_to_numpys_solve():
    A = np.ascontiguousarray(np.tile(np.eye(6), (4, 1, 1)))
    assert grade_kernels.factored(A) is not None
    A[2, 3] = 0.0
    assert grade_kernels.factored(A) is None
    with pytest.raises(ValueError, match=r"b: shape \(5, 6\); the rule is \(4, 6\)"):
        grade_kernels.factored(np.ascontiguousarray(np.tile(np.eye(6), (4, 1, 1)))).solve(np.zeros((5, 6)))


@needs_x86
@pytest.mark.parametrize("name", problems.default_sets())
def test_the_reference_residuals_compiled_are_numpys_on_every_default_set(name, monkeypatch):
    """On the chunks the reference checks (both solvers' answers), and with answers that overflow."""
    calls = []
    real = reference_batch._residuals
    monkeypatch.setattr(reference_batch, "_residuals", lambda *a, **k: calls.append(a) or real(*a, **k))
    pset = problems.get_set(name)
    if pset.has_contacts:  # contact grasps take the conic reference, one by one: the rigid ones are checked here
        pset = pset[np.flatnonzero(~np.asarray(pset.contact_arrays["present"], dtype=bool))]
    if not len(pset):
        pytest.skip(f"{name} has no rigid grasp")
    reference.compute_reference(pset if len(pset) <= 200 else pset[:200])
    monkeypatch.undo()
    assert any(not rows.n_joint for *_, rows, _ in calls) or pset.has_arms, "no chunk of bound rows was checked"
    for w, L, Y, rows, f in calls:
        if rows.n_joint or rows.G.shape[1] != 12:
            continue
        f = f.copy()
        f[::17] *= 1e300
        with np.errstate(all="ignore"):
            want = real(w, L, Y, rows, f, compiled=False)
            got = real(w, L, Y, rows, f, compiled=True)
        for key, a in want.items():
            nonzero = ~((a == 0) & (got[key] == 0)) if a.dtype.kind == "f" and key == "primal" else slice(None)
            assert same_bits(np.asarray(got[key])[nonzero], np.asarray(a)[nonzero]), f"{name}: {key}"


def test_a_residual_kernel_that_drops_nan_fails_its_self_test(monkeypatch):
    kernels = dict(grade_kernels._compile())
    real = kernels["residual_rows"]

    def drops_nan(*args):
        real(*args)
        np.nan_to_num(args[8], copy=False, nan=1.0)  # the primal residual, as a max that skips NaN gives it

    kernels["residual_rows"] = drops_nan
    monkeypatch.setattr(grade_kernels, "_KERNELS", kernels)
    assert reference_batch._residuals_self_test() == "primal differs from numpy's"


def test_the_kernels_compile_once_when_threads_ask_at_the_same_time(monkeypatch):
    monkeypatch.setattr(grade_kernels, "_KERNELS", None)
    got, errors = [], []

    def first_use():
        try:
            got.append(grade_kernels._compile())
        except Exception as exc:  # noqa: BLE001 - the failure is the finding
            errors.append(exc)

    threads = [threading.Thread(target=first_use) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and len(got) == 4 and all(k is got[0] for k in got)
