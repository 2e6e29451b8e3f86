"""The reference in array form gives what the per-instance reference gives: every verdict, answer and
active set on every default set, and the batched KKT check agrees with the per-instance one."""

import numpy as np
import pytest

from ldbench import problems
from ldbench.bench.grade import certificate as C
from ldbench.bench.grade import reference as R
from ldbench.bench.grade import reference_batch as B


def per_instance(pset: problems.ProblemSet) -> list[dict]:
    """The reference of every instance by the per-instance code (``reference._solve_one``)."""
    L, Y = np.asarray(pset.L), np.asarray(pset.Y)
    return [R._solve_one(p, L[i], Y[i]) for i, p in enumerate(pset)]


def assert_same(ref: R.Reference, slow: list[dict]) -> None:
    np.testing.assert_array_equal(ref.verdict, [r["verdict"] for r in slow])
    np.testing.assert_array_equal(ref.f, np.array([r["f"] for r in slow]).reshape(-1, 12))  # bit for bit
    np.testing.assert_array_equal(ref.active_bounds, np.array([r["active_bounds"] for r in slow]).reshape(-1, 12))
    np.testing.assert_array_equal(ref.active_joint, [r["active_joint"] for r in slow])
    np.testing.assert_array_equal(ref.solver_gap, [r["solver_gap"] for r in slow])
    np.testing.assert_array_equal(ref.note, [r["note"] for r in slow])
    for k in ("primal", "stationarity", "complementarity"):
        np.testing.assert_allclose(getattr(ref, k), [r[k] for r in slow], rtol=0, atol=1e-12)
    np.testing.assert_allclose(ref.margin, [r["margin"] for r in slow], rtol=1e-9)


RIGID_DEFAULT_SETS = [n for n in problems.default_sets()
                      if n not in ("palms", "palms-random", "slip", "dual-ur5-palms")]  # contact grasps: one by one


@pytest.mark.parametrize("name", RIGID_DEFAULT_SETS)
def test_every_default_set_gets_the_per_instance_reference(name):
    pset = problems.get_set(name)
    assert not pset.has_contacts
    assert_same(R.compute_reference(pset), per_instance(pset))


def test_mixed_arms_limits_and_equalities_take_the_right_paths(synthetic_arms_set, random_set):
    """A set with arms of two shapes, instances without any limit (closed form), pinned components
    (lower == upper: the per-instance path) and infeasible ones (phase one) in one chunk."""
    arms = list(synthetic_arms_set(40, seed=3))
    plain = [random_set[i] for i in range(40)]
    p = random_set[7]
    pinned = p.replace(lower=np.where(np.arange(12) == 2, 0.5 * p.upper, p.lower),
                       upper=np.where(np.arange(12) == 2, 0.5 * p.upper, p.upper))
    free = p.replace(lower=None, upper=None)
    six = problems.Arms(np.eye(6), np.eye(6), np.zeros(6), np.zeros(6), np.full(6, 1e3), np.full(6, 1e3))
    mixed = problems.ProblemSet("mixed", [*arms[:20], pinned, free, *plain, p.replace(arms=six), *arms[20:]])
    ref = R.compute_reference(mixed)
    assert_same(ref, per_instance(mixed))
    assert {"optimal", "infeasible"} <= set(ref.verdict) and ref.active_joint.any()


def test_batched_kkt_agrees_with_the_per_instance_check(random_set, ref):
    idx = np.flatnonzero(ref.optimal)[:300]
    rng = np.random.default_rng(5)
    f = ref.f[idx].copy()
    f[::3] += 1e-7 * rng.standard_normal((len(f[::3]), 12))  # off the optimum: neither check may pass them
    sub = random_set[idx]
    rows = B.stacked_rows(np.asarray(sub.lower), np.asarray(sub.upper))
    k = B.kkt_batch(np.asarray(sub.weights), np.asarray(sub.L), np.asarray(sub.Y), rows, f)
    for t, p in enumerate(sub):
        exact = C.check_kkt(p, f[t])
        if k["sure"][t]:
            assert exact.ok
            assert exact.primal == pytest.approx(k["primal"][t], abs=1e-15)
            assert exact.stationarity == pytest.approx(k["stationarity"][t], abs=1e-13)
            assert exact.complementarity == pytest.approx(k["complementarity"][t], abs=1e-13)
        np.testing.assert_array_equal(k["active_lower"][t], exact.active_lower)
        np.testing.assert_array_equal(k["active_upper"][t], exact.active_upper)
    assert k["sure"][1::3].mean() > 0.9 and not k["sure"][::3].any()


def test_the_reference_of_a_piece_is_the_piece_of_the_reference(random_set, ref):
    """A worker that builds its own piece and computes its share gets what the driver would have."""
    piece = problems.get_slice("random", 1500, 1800)
    mine = R.compute_reference(piece)
    np.testing.assert_array_equal(mine.verdict, ref.verdict[1500:1800])
    np.testing.assert_array_equal(mine.f, ref.f[1500:1800])
    np.testing.assert_array_equal(mine.active_bounds, ref.active_bounds[1500:1800])
    np.testing.assert_array_equal(mine.cost, ref.cost[1500:1800])


def test_more_rows_near_a_limit_than_free_directions_go_to_the_exact_check(random_set, ref):
    """Seven components of f on a bound: 6 + 7 columns in 12 rows, the multipliers are not unique."""
    i = int(np.flatnonzero(ref.optimal)[0])
    p, f = random_set[i], ref.f[i]
    lower = np.where(np.arange(12) < 7, f, -np.inf)
    q = p.replace(lower=lower, upper=np.full(12, np.inf))
    s = problems.ProblemSet("crowded", [q, p])
    rows = B.stacked_rows(np.asarray(s.lower), np.asarray(s.upper))
    k = B.kkt_batch(np.asarray(s.weights), np.asarray(s.L), np.asarray(s.Y), rows, np.vstack([f, f]))
    assert not k["sure"][0] and k["sure"][1]
    assert_same(R.compute_reference(s), per_instance(s))
