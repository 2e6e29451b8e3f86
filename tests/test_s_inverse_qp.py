"""s-inverse-qp: the exact QP in the paper's eps-space against the certified reference on every set, the
exact QP backends, hand-derived cases, hypothesis instances (feasible, infeasible, degenerate) and the
warm start."""

from __future__ import annotations

import functools
import warnings
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ldbench import methods, problems
from ldbench.bench import cli
from ldbench.bench.grade import reference as R
from ldbench.methods import MethodError, qp_common
from ldbench.methods.s_inverse_qp import SInverseQP

# Small options for the sets whose defaults are long trajectories (the test budget is about a minute).
SMALL_OPTIONS = {"lift": {"rate": 50.0}, "dual-panda": {"rate": 20.0}, "dual-ur5": {"rate": 20.0},
                 "palms-random": {"size": 60}, "dual-ur5-palms": {"rate": 10.0}}
TOL = 1e-9  # agreement with the optimum, N and N·m
FORCE = np.array([True] * 3 + [False] * 3 + [True] * 3 + [False] * 3)
BEAM = dict(mass=10.0, inertia=np.diag([0.1, 0.8, 0.9]), r1=[0.5, 0.0, 0.0], r2=[-0.5, 0.0, 0.0])


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def solve_each(method, ps):
    """solve() over the set, reset at every trajectory start (as the runner does)."""
    out = [None] * len(ps)
    for _, idx in ps.trajectories():
        method.reset()
        for i in idx:
            out[int(i)] = method.solve(ps[int(i)])
    return out


def si_distance(p, f, g):
    """Largest force and torque difference in N and N·m (instances written in another length unit carry
    extra["length_unit"], the metres per unit: forces scale by it, torques by its square)."""
    unit = float(p.extra["length_unit"]) if "length_unit" in p.extra else 1.0
    d = np.abs(np.asarray(f) - np.asarray(g))
    return d[FORCE].max() * unit, d[~FORCE].max() * unit**2


def exact_optimum(p, at_lower, at_upper, facets=None):
    """The optimum with the limit rows ``at_lower``/``at_upper`` held as equalities, in rational arithmetic:
    W f + L^T nu + G_A^T mu = 0, L f = Y, G_A f = b_A (dependent active rows left out). On contact instances
    the rows of the pyramid with ``facets`` sides."""
    rows = R.limit_rows(p, facets=facets)
    active = at_lower | at_upper
    G = rows.G[active]
    b = np.where(at_upper[active], rows.upper[active], rows.lower[active])
    keep: list[int] = []
    for k in range(len(G)):
        trial = np.vstack([np.asarray(p.L), G[keep + [k]]])
        if np.linalg.matrix_rank(trial) == trial.shape[0]:
            keep.append(k)
    A = np.vstack([np.asarray(p.L), G[keep]])
    rhs = np.concatenate([np.asarray(p.Y), b[keep]])
    n, m = 12, A.shape[0]
    K = [[Fraction(0)] * (n + m) for _ in range(n + m)]
    for i in range(n):
        K[i][i] = Fraction(float(p.weights[i]))
    for r in range(m):
        for c in range(n):
            K[n + r][c] = K[c][n + r] = Fraction(float(A[r, c]))
    v = [Fraction(0)] * n + [Fraction(float(x)) for x in rhs]
    for c in range(n + m):  # Gauss-Jordan on the non-singular KKT matrix
        piv = next(r for r in range(c, n + m) if K[r][c] != 0)
        K[c], K[piv], v[c], v[piv] = K[piv], K[c], v[piv], v[c]
        for r in range(n + m):
            if r != c and K[r][c] != 0:
                fac = K[r][c] / K[c][c]
                K[r] = [x - fac * y for x, y in zip(K[r], K[c])]
                v[r] -= fac * v[c]
    return np.array([float(v[i] / K[i][i]) for i in range(n)])


def check_solved_honestly(p, sol):
    """A solved answer meets L f = Y to rounding and every limit to 1e-9 of its scale (on contact grasps
    the rows of the 8-sided pyramid it enforces)."""
    rows = R.limit_rows(p, facets=R.PYRAMID_FACETS if p.contacts is not None else None)
    scale = max(1.0, np.abs(sol.f).max())
    lever = max(1.0, np.abs(p.r1).max(), np.abs(p.r2).max())
    assert np.abs(np.asarray(p.L) @ sol.f - p.Y).max() <= 1e-12 * scale * lever
    g = rows.G @ sol.f
    assert (g - rows.upper <= 1e-9 * rows.scale).all() and (rows.lower - g <= 1e-9 * rows.scale).all()


# --- the reference on every set -----------------------------------------------------------------------

@pytest.mark.parametrize("name", problems.available_sets())
def test_agrees_with_the_reference_on_every_set(name):
    ps = problems.get_set(name, **SMALL_OPTIONS.get(name, {}))
    ref = R.get_reference(ps)
    m = SInverseQP()
    batch = m.solve_batch(ps)
    each = solve_each(m, ps)
    # The batched kernel does the same arithmetic as one call per instance.
    np.testing.assert_array_equal(np.array([s.f for s in each]), batch.f)
    assert [s.status for s in each] == list(batch.status)
    # On contact grasps s-inverse-qp enforces the inscribed 8-sided pyramid: the pyramid reference applies.
    facets = R.PYRAMID_FACETS if ps.has_contacts else None
    verdict, ref_f = (ref.pyramid_verdict, ref.pyramid_f) if facets else (ref.verdict, ref.f)
    assert (batch.status[verdict == "optimal"] == "solved").all(), name
    assert (batch.status[verdict == "infeasible"] == "infeasible").all(), name
    assert np.isnan(batch.f[verdict == "infeasible"]).all()
    for i in np.flatnonzero(verdict == "optimal"):
        p = ps[int(i)]
        dF, dn = si_distance(p, batch.f[i], ref_f[i])
        if max(dF, dn) > TOL:
            # The reference itself is off by more than TOL here (lever-arm: its residual of L f = Y shows
            # it): judge against the exact optimum on the reference's active set instead.
            kkt = R.check_kkt(p, ref_f[i], facets=facets)
            exact = exact_optimum(p, kkt.active_lower, kkt.active_upper, facets)
            dF, dn = si_distance(p, batch.f[i], exact)
        assert dF <= TOL and dn <= TOL, (name, int(i), p.name, dF, dn)
        check_solved_honestly(p, each[int(i)])


def test_long_lever_arms_match_the_exact_optimum():
    """lever-arm has no limits, so its reference is the closed-form weighted minimum norm. Solved through the
    normal equations (cond(L)^2 ~ 1e8 at 100 m) it was off by 2.4e-9 N·m at 80 m and failed its own KKT
    check at 50 m and 100 m; the reference now uses a minimum-norm least-squares solve with refinement.
    Both it and s-inverse-qp stay within 1e-10 of the optimum computed in rational arithmetic."""
    ps = problems.get_set("lever-arm")
    ref = R.get_reference(ps)
    m = SInverseQP()
    worst_ref = worst_ours = 0.0
    for i in np.flatnonzero(ref.optimal & ~ref.active):
        p = ps[int(i)]
        none = np.zeros(len(R.limit_rows(p).lower), dtype=bool)
        exact = exact_optimum(p, none, none)
        worst_ref = max(worst_ref, *si_distance(p, ref.f[i], exact))
        worst_ours = max(worst_ours, *si_distance(p, m.solve(p).f, exact))
    assert worst_ours <= 1e-10
    assert worst_ref <= 1e-10
    assert ref.optimal.all()


# --- the exact QP backends ----------------------------------------------------------------------------

@pytest.mark.parametrize("solver", ["daqp", "quadprog"])
@pytest.mark.parametrize("name", problems.available_sets())
def test_agrees_with_the_exact_qp_backends(solver, name):
    """Same verdict and the same optimum as the exact (active-set) backends of qp-qpsolvers, wherever the
    backend answers (a backend that gives up, status failed, is not a verdict)."""
    ps = problems.get_set(name, **SMALL_OPTIONS.get(name, {}))
    if name == "random":
        ps = ps[::4]
    q = methods.get(f"qp-qpsolvers[solver={solver}]")
    ours = SInverseQP().solve_batch(ps)
    for i, p in enumerate(ps):
        theirs = q.solve(p)
        if theirs.status == "failed":
            continue
        assert theirs.status == ours.status[i], (solver, p.name, theirs.status, ours.status[i])
        if theirs.status == "solved":
            dF, dn = si_distance(p, ours.f[i], theirs.f)
            assert dF <= TOL and dn <= TOL, (solver, p.name, dF, dn)


# --- hand-derived ---------------------------------------------------------------------------------------

def beam(**changes):
    return problems.LoadProblem(**{**BEAM, **changes})


def bounds(**limits):
    """lower/upper with the given components bounded: name -> (lo, hi); names F1x..n2z."""
    names = [f"{part}{a}" for part in ("F1", "n1", "F2", "n2") for a in "xyz"]
    lo, hi = np.full(12, -np.inf), np.full(12, np.inf)
    for key, (a, b) in limits.items():
        lo[names.index(key)], hi[names.index(key)] = a, b
    return {"lower": lo, "upper": hi}


def test_beam_without_limits_is_the_minimum_norm_split():
    # Equal lifts of 49.05 N and no wrist moments: the forces' moments cancel about the CoM. The paper's
    # eps = 0 would instead apply -/+24.525 N·m; here eps = c1 Y - L1 f1 = (0, 0, 0, 0, -24.525, 0).
    sol = SInverseQP().solve(beam())
    assert sol.status == "solved"
    np.testing.assert_allclose(sol.f, [0, 0, 49.05, 0, 0, 0, 0, 0, 49.05, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(sol.eps, [0, 0, 0, 0, -24.525, 0], atol=1e-12)


def test_beam_with_an_active_force_bound():
    # F1z <= 30: F2z = 68.1; the moment balance -0.5 F1z + 0.5 F2z = n1y + n2y shares 19.05 N·m equally.
    sol = SInverseQP().solve(beam(**bounds(F1z=(-100.0, 30.0))))
    assert sol.status == "solved"
    np.testing.assert_allclose(sol.f, [0, 0, 30, 0, 9.525, 0, 0, 0, 68.1, 0, 9.525, 0], atol=1e-12)


def test_beam_that_cannot_be_lifted_is_certified_infeasible():
    p = beam(**bounds(F1z=(-100.0, 40.0), F2z=(-100.0, 40.0)))  # 80 N < 98.1 N
    sol = SInverseQP().solve(p)
    assert sol.status == "infeasible" and np.isnan(sol.f).all() and "infeasible" in sol.message
    fallback = SInverseQP(fallback="least-violation").solve(p)
    assert fallback.status == "infeasible"
    np.testing.assert_allclose(fallback.f, qp_common.least_violation(p), atol=1e-9)


def test_f_does_not_depend_on_c1_and_eps_moves_by_the_motion_part():
    # L1 f1 = c1 Y - eps (eq. 23), so eps(c1') - eps(c1) = (c1' - c1) Y at the same optimal f.
    p = problems.get_set("random")[7]
    a, b = SInverseQP(c1=0.2).solve(p), SInverseQP(c1=0.9).solve(p)
    assert a.status == b.status == "solved"
    np.testing.assert_allclose(a.f, b.f, atol=1e-12 * np.abs(a.f).max())
    np.testing.assert_allclose(b.eps - a.eps, 0.7 * p.Y, atol=1e-12 * np.abs(a.f).max())
    L1 = np.asarray(p.L1)
    np.testing.assert_allclose(L1 @ a.f[:6], 0.2 * p.Y - a.eps, atol=1e-12 * np.abs(a.f).max())


def test_weights_parameter_changes_the_optimum_like_the_qp_backend():
    p = problems.get_set("random")[11]
    for weights in ("ones", "length", np.linspace(0.5, 3.0, 12)):
        ours = SInverseQP(weights=weights, length=0.5).solve(p)
        theirs = methods.get("qp-qpsolvers", solver="quadprog", weights=weights, length=0.5).solve(p)
        assert ours.status == theirs.status == "solved"
        assert max(si_distance(p, ours.f, theirs.f)) <= TOL


def test_bad_parameters_name_the_rule():
    with pytest.raises(MethodError, match="c1=1.5.*eq. 21"):
        SInverseQP(c1=1.5)
    with pytest.raises(MethodError, match="fallback='nearest'"):
        SInverseQP(fallback="nearest")
    with pytest.raises(MethodError, match="weights"):
        SInverseQP(weights=np.ones(11))
    m = methods.get("s-inverse-qp[c1=0.25,fallback=least-violation]")
    assert m.params["c1"] == 0.25 and m.key == "s-inverse-qp[c1=0.25,fallback=least-violation]"
    assert m.capabilities == {"force_limits", "torque_limits", "weights", "warm_start", "batch", "infeasibility",
                              "contacts"}
    with pytest.raises(MethodError, match="facets=2.*facets >= 3"):
        SInverseQP(facets=2)


# --- degenerate constructions -----------------------------------------------------------------------------

def reference_of(p):
    ref = R.compute_reference(problems.ProblemSet("case", [p]))
    return ref.verdict[0], ref.f[0]


def assert_matches_reference(p, method=None):
    verdict, f_ref = reference_of(p)
    sol = (method or SInverseQP()).solve(p)
    if verdict == "optimal":
        assert sol.status == "solved", sol.message
        assert max(si_distance(p, sol.f, f_ref)) <= TOL * max(1.0, np.abs(f_ref).max())
        check_solved_honestly(p, sol)
    elif verdict == "infeasible":
        assert sol.status == "infeasible"
    return sol, verdict


def test_zero_wrench():
    free_fall = dict(accel=[0.0, 0.0, -9.81])  # a = g, no rotation: Y = 0
    sol = SInverseQP().solve(beam(**free_fall, **bounds(F1z=(-1.0, 1.0), n2y=(-1.0, 1.0))))
    assert sol.status == "solved" and np.abs(sol.f).max() == 0.0
    # A bound that excludes 0 forces an internal squeeze F2z = -F1z = -1, against the reference.
    sol, verdict = assert_matches_reference(beam(**free_fall, **bounds(F1z=(1.0, 5.0))))
    assert verdict == "optimal" and sol.f[2] == pytest.approx(1.0) and sol.f[8] == pytest.approx(-1.0)


def test_tied_violations_are_resolved_symmetrically():
    # A pure moment about z is split equally; |n_iz| <= 0.5 cuts both arms' share by the same amount.
    p = beam(alpha=[0.0, 0.0, 2.0], **bounds(n1z=(-0.5, 0.5), n2z=(-0.5, 0.5)))
    sol, verdict = assert_matches_reference(p)
    assert verdict == "optimal"
    assert sol.f[5] == pytest.approx(0.5, abs=1e-12) and sol.f[11] == pytest.approx(0.5, abs=1e-12)


def test_bound_exactly_at_the_unconstrained_optimum():
    # Both lifts sit exactly on their bounds with zero multipliers. (quadprog reports this feasible
    # instance as infeasible, so the reference flags it; the answer is known by hand.)
    p = beam(**bounds(F1z=(0.0, 49.05), F2z=(0.0, 49.05)))
    sol = SInverseQP().solve(p)
    assert sol.status == "solved"
    np.testing.assert_allclose(sol.f, [0, 0, 49.05, 0, 0, 0, 0, 0, 49.05, 0, 0, 0], atol=1e-12)
    check_solved_honestly(p, sol)


def arms_with_repeated_rows(limit: float, extra_columns):
    """Arm 1 with J1 = [I | extra columns], arm 2 with J2 = I, no bias: tau = J^T f_i."""
    J1 = np.hstack([np.eye(6), np.array(extra_columns, dtype=float).T])
    tau1 = np.full(J1.shape[1], 1e4)
    tau1[2] = limit
    for k, col in enumerate(extra_columns):
        tau1[6 + k] = limit * np.abs(col).max()
    return problems.Arms(J1=J1, J2=np.eye(6), bias1=np.zeros(J1.shape[1]), bias2=np.zeros(6),
                         tau_max1=tau1, tau_max2=np.full(6, 1e4))


def test_parallel_and_redundant_torque_rows_match_the_single_bound():
    # Joint rows 2, 6 (the same column) and 7 (twice it, twice the limit) all say |F1z| <= 40: three
    # parallel active constraints; the optimum is the one with the single bound F1z <= 40.
    ez = np.eye(6)[2]
    p = beam(arms=arms_with_repeated_rows(40.0, [ez, 2.0 * ez]))
    single = SInverseQP().solve(beam(**bounds(F1z=(-40.0, 40.0))))
    sol, verdict = assert_matches_reference(p)
    assert verdict == "optimal" and sol.f[2] == pytest.approx(40.0, abs=1e-12)
    np.testing.assert_allclose(sol.f, single.f, atol=1e-12)
    assert np.isfinite(SInverseQP(torque_limits=False).solve(p).f).all()
    assert SInverseQP(torque_limits=False).solve(p).f[2] == pytest.approx(49.05)


def test_every_bound_active():
    rng = np.random.default_rng(5)
    p = problems.get_set("random")[3]
    eps = rng.normal(0.0, 5.0, 6)
    f_star = qp_common.formulate(p).min_norm() + np.asarray(p.N) @ eps
    fixed = p.replace(lower=f_star, upper=f_star)  # a single feasible point
    sol = SInverseQP().solve(fixed)
    assert sol.status == "solved"
    np.testing.assert_allclose(sol.f, f_star, atol=1e-9)
    shifted = f_star.copy()
    shifted[2] += 1e-3  # off L f = Y: no f meets twelve equalities
    assert SInverseQP().solve(p.replace(lower=shifted, upper=shifted)).status == "infeasible"


# --- hypothesis: random feasible, infeasible and degenerate instances --------------------------------------

@st.composite
def instances(draw, feasible: bool):
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    mass = draw(st.floats(0.5, 30.0))
    dims = rng.uniform(0.1, 1.0, 3)
    q = rng.standard_normal(4)
    w, x, y, z = q / np.linalg.norm(q)
    Rm = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                   [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                   [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    K = Rm @ problems.sets.box_inertia(mass, dims) @ Rm.T
    r1 = rng.uniform(-1.0, 1.0, 3)
    r2 = -r1 + rng.uniform(-0.2, 0.2, 3) * draw(st.sampled_from([0.0, 1.0]))
    motion = dict(accel=rng.normal(0, 2, 3), omega=rng.normal(0, 1, 3), alpha=rng.normal(0, 2, 3))
    weights = draw(st.sampled_from([np.ones(12), rng.uniform(0.2, 5.0, 12)]))
    p = problems.LoadProblem(mass=mass, inertia=K, r1=r1, r2=r2, weights=weights, **motion)
    # Bound kinds per component: unbounded, one-sided, two-sided, tight (a bound at the point), fixed.
    kinds = draw(st.lists(st.sampled_from(["none", "low", "high", "both", "tight", "fixed"]), min_size=12, max_size=12))
    eps = rng.normal(0.0, mass * 3.0, 6)
    f_star = qp_common.formulate(p).min_norm() + np.asarray(p.N) @ eps  # feasible by construction
    lo, hi = np.full(12, -np.inf), np.full(12, np.inf)
    for j, kind in enumerate(kinds):
        a, b = rng.exponential(mass * 2.0, 2)
        if kind in ("low", "both"):
            lo[j] = f_star[j] - a
        if kind in ("high", "both"):
            hi[j] = f_star[j] + b
        if kind == "tight":
            lo[j], hi[j] = f_star[j] - a, f_star[j]
        if kind == "fixed":
            lo[j] = hi[j] = f_star[j]
    if not feasible:
        # The two arms' forces along an axis cannot add up to Y's component there.
        axis = int(np.argmax(np.abs(p.Y[:3])))
        cap = abs(p.Y[axis]) * draw(st.floats(0.05, 0.45))
        for j in (axis, 6 + axis):
            lo[j], hi[j] = -cap, cap
    return p.replace(lower=lo, upper=hi)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(feasible=True))
def test_hypothesis_feasible_instances(p):
    sol, verdict = assert_matches_reference(p)
    assert verdict in ("optimal", "flagged")
    assert sol.status == "solved"  # feasible by construction
    check_solved_honestly(p, sol)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(feasible=False))
def test_hypothesis_infeasible_instances(p):
    sol = SInverseQP().solve(p)
    assert sol.status == "infeasible" and np.isnan(sol.f).all()
    verdict, _ = reference_of(p)
    assert verdict in ("infeasible", "flagged")


@functools.cache
def unrelated_instance():
    return problems.get_set("random", size=10)[0]


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(feasible=True), st.floats(0.0, 1.0))
def test_hypothesis_c1_and_warm_start_change_nothing_but_eps(p, c1):
    base = SInverseQP().solve(p)
    other = SInverseQP(c1=c1)
    other.solve(unrelated_instance())  # a warm start from an unrelated instance
    again = other.solve(p)
    assert again.status == base.status == "solved"
    assert max(si_distance(p, again.f, base.f)) <= 1e-12 * max(1.0, np.abs(base.f).max())


# --- warm start --------------------------------------------------------------------------------------------

def limited_lift(wrist: float = 0.5, lift_1: float = 20.2):
    """The lift trajectory with force and wrist-torque bounds that become active along the way (with
    wrist=0.04, lift_1=20.3 a stretch in the middle is infeasible)."""
    lift = problems.get_set("lift", rate=100.0)
    limit = np.array([0.006, 1.0, lift_1, 1.0, wrist, 1.0, 0.006, 1.0, 30.0, 1.0, wrist, 1.0])
    return problems.ProblemSet("limited-lift", [p.replace(lower=-limit, upper=limit) for p in lift])


@pytest.mark.parametrize("build", [limited_lift, lambda: limited_lift(0.04, 20.3),
                                   lambda: problems.get_set("dual-panda-heavy")],
                         ids=["lift-active-bounds", "lift-infeasible-stretch", "dual-panda-heavy"])
def test_warm_start_changes_the_work_not_the_answer(build):
    ps = build()
    warm = SInverseQP()
    warm_solutions = solve_each(warm, ps)  # reset only at the trajectory start
    cold = SInverseQP()
    cold_solutions = []
    for p in ps:
        cold.reset()
        cold_solutions.append(cold.solve(p))
    assert [s.status for s in warm_solutions] == [s.status for s in cold_solutions]
    for a, b in zip(warm_solutions, cold_solutions):
        np.testing.assert_array_equal(a.f, b.f)  # the answer is recomputed from the final active set alone
    warm_work = sum(s.info["iterations"] for s in warm_solutions)
    cold_work = sum(s.info["iterations"] for s in cold_solutions)
    assert warm_work <= cold_work
    assert warm_work < cold_work  # limits are active along the way, and the warm start saves work
    if build is limited_lift:
        assert cold_work >= 50 and warm_work <= 5


def test_batch_warm_start_follows_trajectories():
    ps = limited_lift()
    m = SInverseQP()
    batch = m.solve_batch(ps)
    each = solve_each(m, ps)
    np.testing.assert_array_equal(batch.f, np.array([s.f for s in each]))
    np.testing.assert_array_equal(batch.info["iterations"], [s.info["iterations"] for s in each])


# --- the speed command ---------------------------------------------------------------------------------------

def test_speed_command_prints_ratios(capsys):
    args = ["speed", "--set", "random[size=50]", "--methods", "s-inverse", "s-inverse-qp",
            "--sample", "20", "--rounds", "1"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "solve / s-inverse-qp" in out and "batch ns/instance" in out
    line = next(line for line in out.splitlines() if line.startswith("s-inverse-qp "))
    assert line.split()[4] == "1"  # its own ratio
    assert "first call" in out


def test_speed_command_rejects_bad_input(capsys):
    assert cli.main(["speed", "--methods", "no-such-method", "--sample", "5"]) == 2
    assert cli.main(["speed", "--sample", "0"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 2
