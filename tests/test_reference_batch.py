"""The reference in array form gives what the per-instance reference gives: every verdict, answer and
active set on every default set, the batched KKT check agrees with the per-instance one, and the direct
C calls of DAQP and quadprog give the wrappers' answers bit for bit."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ldbench import problems
from ldbench.bench.grade import certificate as C
from ldbench.bench.grade import native_qp as N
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


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), count=st.integers(0, 6), both=st.booleans())
def test_compiled_multipliers_are_the_least_squares_solution(seed, count, both):
    """``_multipliers_one`` against numpy's least squares on the same columns: the stationarity residual,
    the sign test and the complementarity residual; a row near both of its limits gives two opposite
    columns, which have no unique multipliers."""
    rng = np.random.default_rng(seed)
    L, G = rng.standard_normal((1, 6, 12)), np.eye(12)[None] * rng.uniform(0.5, 2.0, (1, 12, 1))
    grad = rng.standard_normal((1, 12))
    chosen = rng.choice(12, count, replace=False)
    up_side = rng.random(count) < 0.5
    cand_up, cand_lo = np.zeros((1, 12), bool), np.zeros((1, 12), bool)
    cand_up[0, chosen[up_side]], cand_lo[0, chosen[~up_side]] = True, True
    if both and count:
        cand_up[0, chosen[0]] = cand_lo[0, chosen[0]] = True
    up_slack, lo_slack = rng.uniform(0, 1e-3, (1, 12)), rng.uniform(0, 1e-3, (1, 12))
    fw = np.array([rng.uniform(0.5, 2.0)])
    st_, cp, rank, positive = B._multipliers()(L, G, grad, cand_up, cand_lo, up_slack, lo_slack, fw)
    rows_up, rows_lo = np.flatnonzero(cand_up[0]), np.flatnonzero(cand_lo[0])
    cols = np.hstack([L[0].T, G[0, rows_up].T, -G[0, rows_lo].T])
    y = np.linalg.lstsq(cols, -grad[0], rcond=None)[0]
    assert rank[0] == (not (both and count))
    if not rank[0]:
        return  # no unique multipliers: kkt_batch does not certify the instance (its ``sure`` needs full rank)
    residual = np.abs(grad[0] + cols @ y).max() / (np.abs(grad[0]) + np.abs(cols) @ np.abs(y)).max()
    assert st_[0] == pytest.approx(residual, rel=1e-6, abs=1e-15)
    mult = y[6:]
    assert positive[0] == bool((mult > 0).all())
    mu = np.zeros(12)
    np.add.at(mu, np.concatenate([rows_up, rows_lo]), mult * np.concatenate([np.ones(len(rows_up)), -np.ones(len(rows_lo))]))
    slack = np.where(mu > 0, up_slack[0], np.where(mu < 0, lo_slack[0], 0.0))
    assert cp[0] == pytest.approx((np.abs(mu) * slack).max(initial=0.0) / fw[0], rel=1e-9, abs=1e-300)


def test_an_overflowing_gradient_is_left_to_the_exact_check(random_set):
    """Weights of 1e308 (finite, allowed) make the gradient ``W f`` overflow: the residuals are NaN, as in the
    per-instance check, which flags the instances; the compiled check must not drop the NaN and certify them."""
    huge = np.full(12, 1e308)
    free = [random_set[i].replace(weights=huge, lower=np.full(12, -np.inf), upper=np.full(12, np.inf)) for i in range(3)]
    limited = [random_set[i].replace(weights=huge) for i in range(3, 6)]
    s = problems.ProblemSet("huge-weights", free + limited)
    with np.errstate(all="ignore"):
        ref, slow = R.compute_reference(s), per_instance(s)
    assert [r["verdict"] for r in slow] == ["flagged"] * 6
    np.testing.assert_array_equal(ref.verdict, [r["verdict"] for r in slow])
    assert np.isnan(ref.stationarity).all()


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


# ----------------------------------------------------------------------------------------------------
# DAQP and quadprog called through their C entry points (native_qp) give the wrappers' answers bit for bit

def test_the_direct_solver_calls_are_in_use_here():
    """On the installed versions the self-test passes, with the loops in Python and compiled; otherwise the
    reference silently loses its speed."""
    assert N.reason() == "" and N.compiled_loops()


def solve_pair_both_ways(monkeypatch, w, L, Y, rows):
    direct = B.solve_pair(w, L, Y, rows)
    with monkeypatch.context() as m:
        m.setattr(N, "available", lambda: False)
        wrapped = B.solve_pair(w, L, Y, rows)
    return direct, wrapped


def assert_pair_equal(direct, wrapped):
    assert direct[0] == wrapped[0] and direct[2] == wrapped[2]          # statuses, message for message
    for d, r in ((direct[1], wrapped[1]), (direct[3], wrapped[3])):      # answers, bit for bit
        assert d.tobytes() == r.tobytes()


@pytest.mark.parametrize("name", RIGID_DEFAULT_SETS)
def test_direct_solver_calls_match_the_wrappers_on_every_default_set(name, monkeypatch):
    pset = problems.get_set(name)
    L, Y, w = np.asarray(pset.L), np.asarray(pset.Y), np.asarray(pset.weights)
    for idx, arms in R._arm_groups(pset, np.arange(len(pset))):
        rows = B.stacked_rows(np.asarray(pset.lower)[idx], np.asarray(pset.upper)[idx], arms)
        qp = np.flatnonzero((np.isfinite(rows.lower) | np.isfinite(rows.upper)).any(axis=1)
                            & ~(np.isfinite(rows.lower) & (rows.lower == rows.upper)).any(axis=1))
        sub = B.StackedRows(rows.G[qp], rows.lower[qp], rows.upper[qp], rows.n_joint)
        j = idx[qp]
        assert_pair_equal(*solve_pair_both_ways(monkeypatch, w[j], L[j], Y[j], sub))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), joints=st.sampled_from([0, 3, 7]),
       width=st.floats(0.01, 3.0), unlimited=st.floats(0.0, 0.6))
def test_direct_solver_calls_match_the_wrappers_on_drawn_qps(monkeypatch, seed, n, joints, width, unlimited):
    """Random grasp-like QPs around a drawn point: tight and loose boxes, missing bounds (the rows quadprog
    gets depend on them), joint rows, infeasible ones (Y pushed far out)."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(0.1, 10.0, (n, 12))
    L = rng.standard_normal((n, 6, 12))
    f0 = rng.standard_normal((n, 12))
    Y = np.einsum("nij,nj->ni", L, f0) * np.where(rng.uniform(size=(n, 1)) < 0.2, 30.0, 1.0)
    lower, upper = f0 - width * rng.uniform(0.1, 1, (n, 12)), f0 + width * rng.uniform(0.1, 1, (n, 12))
    pattern = rng.uniform(size=(2, 12)) < unlimited  # one pattern per draw, another per half of the draws
    lower[:, pattern[0]] = -np.inf
    upper[: n // 2, pattern[1]] = np.inf
    arms = None
    if joints:
        J1, J2 = rng.standard_normal((n, 6, joints)), rng.standard_normal((n, 6, joints))
        tau = lambda J, f: np.abs(np.einsum("nij,ni->nj", J, f)) * rng.uniform(0.5, 2, (n, joints)) + 0.1
        arms = {"J1": J1, "J2": J2, "bias1": np.zeros((n, joints)), "bias2": np.zeros((n, joints)),
                "tau_max1": tau(J1, f0[:, :6]), "tau_max2": tau(J2, f0[:, 6:])}
    rows = B.stacked_rows(lower, upper, arms)
    direct, wrapped = solve_pair_both_ways(monkeypatch, w, L, Y, rows)
    assert_pair_equal(direct, wrapped)


def test_an_unknown_solver_version_falls_back_to_the_wrappers(monkeypatch, random_set):
    """Struct layouts are only trusted on the versions they were read from: elsewhere the wrappers answer."""
    try:
        with monkeypatch.context() as m:
            m.setattr(N, "VERIFIED", {"daqp": ("0.0.1",), "quadprog": N.VERIFIED["quadprog"]})
            N._entry_points.cache_clear()
            N.reason.cache_clear()
            with pytest.warns(UserWarning, match="through their Python wrappers"):
                assert N.reason().startswith("daqp ") and "is not a version" in N.reason()
            assert not N.available()
            sub = random_set[np.arange(200)]
            assert_same(R.compute_reference(sub), per_instance(sub))
    finally:
        N._entry_points.cache_clear()
        N.reason.cache_clear()
    assert N.available()


def test_the_batched_phase_one_is_the_per_instance_lp(random_set, ref, synthetic_arms_set):
    """The same LP number for number (margins bit for bit), also with missing bounds and joint rows; and
    its value is the least scaled violation, as scipy's linprog finds it on the dense LP written out here."""
    from scipy.optimize import linprog

    infeasible = random_set[np.flatnonzero(ref.infeasible)[:40]]
    arms = synthetic_arms_set(60, seed=4)
    for pset in (infeasible, arms):
        for idx, stacked in R._arm_groups(pset, np.arange(len(pset))):
            rows = B.stacked_rows(np.asarray(pset.lower)[idx], np.asarray(pset.upper)[idx], stacked)
            L, Y = np.asarray(pset.L)[idx], np.asarray(pset.Y)[idx]
            batch = B.phase_one_batch(rows, L, Y)
            one = np.array([C.phase_one_rows(rows.rows(t), L[t], Y[t]) for t in range(len(idx))])
            assert batch.tobytes() == one.tobytes()
            for t in range(0, len(idx), 7):
                r = rows.rows(t)
                up, lo = np.isfinite(r.upper), np.isfinite(r.lower)
                A_ub = np.vstack([np.hstack([r.G[up], -r.scale[up, None]]), np.hstack([-r.G[lo], -r.scale[lo, None]])])
                res = linprog(np.eye(13)[12], A_ub=A_ub, b_ub=np.concatenate([r.upper[up], -r.lower[lo]]),
                              A_eq=np.hstack([L[t], np.zeros((6, 1))]), b_eq=Y[t],
                              bounds=[(None, None)] * 12 + [(0, None)], method="highs")
                assert res.status == 0 and batch[t] == pytest.approx(res.fun, rel=1e-7, abs=1e-12)
    assert (B.phase_one_batch(B.stacked_rows(np.asarray(infeasible.lower), np.asarray(infeasible.upper)),
                              np.asarray(infeasible.L), np.asarray(infeasible.Y)) > C.INFEASIBLE_MARGIN).all()
