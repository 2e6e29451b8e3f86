"""Contact grasps with friction: the Contact model, its constraints, the contact metrics, the conic
reference, the contact sets and what every limit-aware method does with them."""

from __future__ import annotations

import math
import multiprocessing
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ldbench import methods, problems
from ldbench.bench.grade import certificate, contact_metrics, contact_reference, metrics
from ldbench.bench.grade import reference as R
from ldbench.methods import contacts as contact_rows
from ldbench.methods.contract import run_contract
from ldbench.problems import Contact, ProblemError
from ldbench.problems.sets import box_inertia, palms

G = 9.81
SMALL = {"palms-random": {"size": 60}, "dual-ur5-palms": {"rate": 10.0}}
CONTACT_SETS = ("palms", "palms-random", "slip", "dual-ur5-palms")


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def contact_set(name):
    return problems.get_set(name, **SMALL.get(name, {}))


def box(mu=0.5, bound=None, patch=False, **motion):
    """The 2 kg box of ``palms`` between point contacts (or patches) with normals +-x."""
    lower = upper = None
    if bound is not None:
        upper, lower = np.full(12, np.inf), np.full(12, -np.inf)
        upper[[0, 6]], lower[[0, 6]] = bound, -bound
    return problems.LoadProblem(mass=2.0, inertia=box_inertia(2.0, palms.DIMS), r1=[0.2, 0, 0],
                                r2=[-0.2, 0, 0], lower=lower, upper=upper, contacts=palms.contacts(mu, patch), **motion)


# --- the hand-derived palms case ------------------------------------------------------------------------

def test_two_kilogram_box_between_palms_by_hand():
    """A 2 kg box held statically between point contacts with normals +-x, mu = 0.5. Force balance: the two
    vertical friction forces carry m g = 19.62 N, 9.81 N each by symmetry (the moment about y forces
    F1z = F2z). The cone |F_t| <= mu F_n then needs F_n >= 9.81 / 0.5 = 19.62 N; the squeeze is the only
    free quantity and the cost 1/2 |f|^2 grows with it, so the exact-cone minimum-norm answer is
    F1 = (19.62, 0, 9.81) N, F2 = (-19.62, 0, 9.81) N, n_i = 0. With mu = 0.3 the normal force needed is
    9.81 / 0.3 = 32.7 N; a bound of 30 N on it leaves no answer (40 N leaves F_n = 32.7 N)."""
    expected = np.array([19.62, 0, 9.81, 0, 0, 0, -19.62, 0, 9.81, 0, 0, 0])
    cases = problems.ProblemSet("hand", [box(), box(0.3, 30.0), box(0.3, 40.0)])
    ref = R.compute_reference(cases)
    assert list(ref.verdict) == ["optimal", "infeasible", "optimal"]
    np.testing.assert_allclose(ref.f[0], expected, atol=1e-9)
    np.testing.assert_allclose(ref.f[2], [32.7, 0, 9.81, 0, 0, 0, -32.7, 0, 9.81, 0, 0, 0], atol=1e-9)
    assert ref.grip_min[0] == pytest.approx(2 * 19.62, abs=1e-8)
    assert ref.margin[1] > R.INFEASIBLE_MARGIN
    for key in ("qp-cvxpy", "qp-osqp", "qp-qpsolvers", "s-inverse-qp", "qp-cvxpy[cone=pyramid]"):
        m = methods.get(key)
        sols = [m.solve(p) for p in cases]
        assert [s.status for s in sols] == ["solved", "infeasible", "solved"], key
        np.testing.assert_allclose(sols[0].f, expected, atol=1e-6, err_msg=key)
        assert sols[2].f[0] == pytest.approx(32.7, abs=1e-6)


def test_palms_set_matches_its_docstring():
    """Every instance's minimum squeeze as derived in ``problems.sets.palms`` (points and patches), the
    infeasible ones, the rolled patch's torsional friction and the pyramid's 21.001 N on ``turned``."""
    ps = problems.get_set("palms")
    ref = R.get_reference(ps)
    for i, p in enumerate(ps):
        s_star = float(p.extra["min_squeeze"])
        if math.isinf(s_star):
            assert ref.verdict[i] == ref.pyramid_verdict[i] == "infeasible", p.name
            continue
        assert ref.verdict[i] == "optimal", p.name
        assert ref.f[i][0] == pytest.approx(s_star, abs=1e-8) and -ref.f[i][6] == pytest.approx(s_star, abs=1e-8)
        assert ref.grip_min[i] == pytest.approx(2 * s_star, abs=1e-7)
    by_name = {p.name: i for i, p in enumerate(ps)}
    assert palms.INSTANCES["lifted"][4] == pytest.approx(2.0 * (G + 2.0) / 2 / 0.5)
    turned = by_name["turned"]
    assert ref.f[turned][0] == pytest.approx(math.hypot(9.81, 0.6667 / 0.4) / 0.5, abs=1e-3)  # 19.901 N
    Ft, psi = math.hypot(9.81, 2 / 3 / 0.4), math.atan2(2 / 3 / 0.4, 9.81)
    pyramid = Ft * math.cos(math.pi / 8 - psi) / (0.5 * math.cos(math.pi / 8))
    assert pyramid == pytest.approx(21.001, abs=5e-4) and ref.pyramid_f[turned][0] == pytest.approx(pyramid, abs=1e-8)
    assert ref.pyramid_f[by_name["static"]][0] == pytest.approx(19.62, abs=1e-8)  # t1 vertical: a vertex
    rolled = ref.f[by_name["rolled-patch"]]
    K_xx = 2.0 / 12.0 * (0.2**2 + 0.2**2)
    assert rolled[3] == pytest.approx(K_xx * 10.0 / 2, abs=1e-8) and rolled[9] == pytest.approx(K_xx * 10.0 / 2, abs=1e-8)


def test_pinv_and_the_s_inverse_slip_on_every_palms_instance():
    """Neither squeezes: pinv's internal force is zero and the S-inverse with eps = 0 adds none, so both
    leave the normal forces at 0 and every contact slips (friction margin -m g / 2 = -9.81 N at rest)."""
    ps = problems.get_set("palms")
    ref = R.get_reference(ps)
    for key in ("pinv", "s-inverse", "s-inverse[c1=0.0]", "s-inverse[c1=1.0]"):
        m = methods.get(key)
        rows = metrics.evaluate(ps, m.solve_batch(ps), ref, m)
        assert rows["slip"].all() and not rows["within_limits"].any(), key
        assert rows["normal_force"].abs().max() <= 1e-9, key
        assert rows["honest"].all() and not rows["lie"].any()  # they claim no contacts: solved is honest
    rows = metrics.evaluate(ps, methods.get("pinv").solve_batch(ps), ref)
    assert rows.loc[0, "friction_margin"] == pytest.approx(-9.81)


# --- every limit-aware method agrees with the reference -------------------------------------------------

# Largest distance (N and N·m, inf-norm) of a solved answer from the reference it is graded on, as the
# method's settings allow (measured on these sets; docs/methods.md), and the share of feasible instances on
# which it may give up ("failed"): none for the active-set methods, 1-2 % for the interior points (CLARABEL
# ends AlmostSolved on 1 of 57 here, on 0 or 1 of 441 in the default palms-random), up to
# 25 % for the first-order backends (iteration limits on degenerate optima, most on dual-ur5-palms).
AGREEMENT = {
    "qp-cvxpy": (1e-4, 0.02),                      # CLARABEL SOCP at 1e-10: up to 9.0e-5 N
    "qp-cvxpy[solver=SCS]": (1e-5, 0.25),          # SOCP, eps 1e-11: 9.0e-7 N; iteration limit near mu*
                                                   # and on 5 of the 21 dual-ur5-palms samples
    "qp-cvxpy[cone=pyramid]": (1e-6, 0.01),        # CLARABEL QP at 1e-12: 6.6e-9 N
    "qp-osqp": (1e-4, 0.1),                        # ADMM at 1e-6: 5.2e-6 N; 2 of 21 on dual-ur5-palms
    "s-inverse-qp": (1e-9, 0.0),
    "qp-qpsolvers[solver=daqp]": (1e-9, 0.0),
    "qp-qpsolvers[solver=quadprog]": (1e-9, 0.0),
    "qp-qpsolvers[solver=highs]": (1e-9, 0.0),
    "qp-qpsolvers[solver=proxqp]": (1e-7, 0.15),   # 2 of 21 on dual-ur5-palms
    "qp-qpsolvers[solver=clarabel]": (1e-6, 0.01),
    "qp-qpsolvers[solver=piqp]": (1e-6, 0.01),
    "qp-qpsolvers[solver=osqp]": (1e-4, 0.15),     # through qpsolvers: 3 of 21 on dual-ur5-palms
}


@pytest.mark.parametrize("name", CONTACT_SETS)
def test_every_limit_aware_method_agrees_with_the_reference(name):
    """Exact-cone methods against the exact conic reference, pyramid methods against the pyramid
    reference: no status the reference contradicts, every solved answer within the method's tolerance,
    every feasible instance solved (the first-order backends may give up on a few) and every infeasible
    one away from a threshold (slip's sweep 1) reported infeasible by the exact active-set methods."""
    ps = contact_set(name)
    ref = metrics.ReferenceArrays.of(R.get_reference(ps))
    away = ps.sweep != 1.0  # slip's borderline instances may go either way
    for key, (tol, may_fail) in AGREEMENT.items():  # may_fail: the share of feasible instances
        m = methods.get(key)
        r = ref.for_method(m)
        b = m.solve_batch(ps)
        status = np.asarray(b.status)
        optimal, infeasible = r.verdict == "optimal", r.verdict == "infeasible"
        assert not (status[infeasible] == "solved").any(), key
        assert not (status[optimal] == "infeasible").any(), key
        solved = optimal & (status == "solved")
        worst = max((np.abs(b.f[i] - r.f[i]).max() for i in np.flatnonzero(solved)), default=0.0)
        assert worst <= tol, (key, name, worst)
        unsolved = optimal & (status != "solved")
        assert (status[unsolved] == "failed").all(), key  # giving up is honest; nothing else is allowed
        if may_fail > 0.01:  # first-order backends may also give up within 1e-5 of slip's threshold
            unsolved &= ~(np.abs(ps.sweep - 1.0) <= 1e-5)
        allowed = 0 if not may_fail else max(1, int(may_fail * optimal.sum()))
        assert unsolved.sum() <= allowed, (key, name, [ps[int(i)].name for i in np.flatnonzero(unsolved)])
        if key in ("s-inverse-qp", "qp-qpsolvers[solver=daqp]", "qp-qpsolvers[solver=quadprog]"):
            assert (status[infeasible & away] == "infeasible").all(), (key, name)


def test_slip_flips_exactly_at_its_threshold():
    """Above mu* (down to mu*(1 + 1e-6)) the exact reference holds the box, below it (from mu*(1 - 1e-6))
    it certifies that nothing can; the pyramid reference flips at its own threshold, which is mu* where the
    tangential force lies on a vertex and 1.0553 mu* on the turned series. qp-cvxpy and s-inverse-qp follow
    their references."""
    ps = problems.get_set("slip")
    ref = R.get_reference(ps)
    cone, pyr = methods.get("qp-cvxpy").solve_batch(ps), methods.get("s-inverse-qp").solve_batch(ps)
    for i, p in enumerate(ps):
        mu, star, star_pyr = (float(p.extra[k]) for k in ("mu", "mu_star", "mu_star_pyramid"))
        assert mu == pytest.approx(p.sweep * star, rel=1e-15)
        if p.sweep != 1.0:
            assert ref.verdict[i] == ("optimal" if p.sweep > 1 else "infeasible"), (p.name, p.sweep)
            assert cone.status[i] == ("solved" if p.sweep > 1 else "infeasible"), (p.name, p.sweep)
        if abs(mu / star_pyr - 1) > 1e-9:
            want = "optimal" if mu > star_pyr else "infeasible"
            assert ref.pyramid_verdict[i] == want, (p.name, p.sweep)
            assert pyr.status[i] == ("solved" if want == "optimal" else "infeasible")
    thresholds = ps.meta["thresholds"]
    assert thresholds["static-2kg"]["mu_star"] == pytest.approx(9.81 / 30)
    assert thresholds["static-5kg"]["mu_star"] == pytest.approx(5 * 9.81 / 2 / 60)
    assert thresholds["turned-2kg"]["mu_star_pyramid"] / thresholds["turned-2kg"]["mu_star"] == pytest.approx(
        math.cos(math.radians(22.5) - math.atan2(2 / 3 / 0.4, 9.81)) / math.cos(math.pi / 8))
    assert thresholds["lifted-2kg"]["mu_star_pyramid"] == pytest.approx(thresholds["lifted-2kg"]["mu_star"])


def test_the_arm_set_holds_the_box_within_the_joint_limits():
    """dual-ur5-palms: the reference holds the box at every sample within the UR5s' effort limits; the
    squeeze costs joint torque (the largest ratio rises over pinv's, which lets the box slip)."""
    ps = contact_set("dual-ur5-palms")
    ref = R.get_reference(ps)
    assert ref.optimal.all() and ps.has_arms
    m = methods.get("s-inverse-qp")
    rows = metrics.evaluate(ps, m.solve_batch(ps), ref, m)
    loose = metrics.evaluate(ps, methods.get("pinv").solve_batch(ps), ref)
    assert rows["within_limits"].all() and not rows["slip"].any() and loose["slip"].all()
    exact = metrics.evaluate(ps, methods.get("qp-cvxpy").solve_batch(ps), ref, methods.get("qp-cvxpy"))
    assert exact.loc[0, "normal_force"] == pytest.approx(2 * 3.0 * G / 2 / 0.6, rel=1e-6)  # at rest, level: 49.05 N
    # the weight lies 15 degrees off a vertex of the 8-sided pyramid: cos(22.5 - 15) / cos(22.5) times more
    pyramid = math.cos(math.radians(7.5)) / math.cos(math.radians(22.5))
    assert rows.loc[0, "normal_force"] == pytest.approx(49.05 * pyramid, rel=1e-9)
    assert rows["tau_ratio"].max() > loose["tau_ratio"].max()


# --- the model: validation, npz, frames -----------------------------------------------------------------

@pytest.mark.parametrize("kwargs, match", [
    (dict(normal=[1.0, 0, 0.1], mu=0.5), r"contact\.normal: \[1\.0, 0\.0, 0\.1\].*unit vector"),
    (dict(normal=[1.0, 0], mu=0.5), r"contact\.normal: shape \(2,\).*shape \(3,\)"),
    (dict(normal=[np.nan, 0, 1], mu=0.5), r"contact\.normal: .*finite"),
    (dict(normal=[1.0, 0, 0], mu=0.0), r"contact\.mu: 0\.0 breaks the rule mu > 0"),
    (dict(normal=[1.0, 0, 0], mu=np.inf), r"contact\.mu: inf breaks the rule mu > 0 and finite"),
    (dict(normal=[1.0, 0, 0], mu="high"), r"contact\.mu: 'high' is not a number"),
    (dict(normal=[1.0, 0, 0], mu=0.5, half_x=-0.1), r"contact\.half_x: -0\.1 breaks the rule half_x >= 0"),
    (dict(normal=[1.0, 0, 0], mu=0.5, half_y=0.1), r"contact\.axis_x: None with .*half_y=0\.1.*axis_x for a patch"),
    (dict(normal=[1.0, 0, 0], mu=0.5, half_x=0.1, axis_x=[1.0, 0, 0]), r"contact\.axis_x: \[1\.0, 0\.0, 0\.0\] has axis_x \. normal = 1.*orthogonal"),
    (dict(normal=[1.0, 0, 0], mu=0.5, half_x=0.1, axis_x=[0, 0, 2.0]), r"contact\.axis_x: .*unit vector"),
])
def test_contact_validation_names_field_value_and_rule(kwargs, match):
    with pytest.raises(ProblemError, match=match):
        Contact(**kwargs)


def test_load_problem_checks_its_contacts():
    c = Contact([1.0, 0, 0], 0.5)
    with pytest.raises(ProblemError, match=r"contacts: 1 items; the rule is exactly two"):
        box().replace(contacts=(c,))
    with pytest.raises(ProblemError, match=r"contacts\[1\]: tuple is not a Contact"):
        box().replace(contacts=(c, (1, 0, 0)))
    assert box().replace(contacts=None).contacts is None and box().has_limits


def test_contact_frames_are_right_handed_and_deterministic():
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        F = Contact(n, 0.4).frame
        np.testing.assert_allclose(F @ F.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(F[0], F[1]), n, atol=1e-12)
        np.testing.assert_array_equal(F, Contact(n.copy(), 0.9).frame)
    # palms: t1 is the vertical for both palms (the pyramid has a vertex on the weight's direction)
    for c in palms.contacts(0.5, False) + palms.contacts(0.5, True):
        assert abs(c.frame[0] @ [0, 0, 1]) == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["palms", "palms-random", "slip", "dual-ur5-palms"])
def test_npz_round_trip_is_bit_identical_with_contacts(name, tmp_path):
    ps = contact_set(name)
    back = problems.ProblemSet.load(ps.save(tmp_path / f"{name}.npz"))
    assert len(back) == len(ps)
    for a, b in zip(ps, back):
        assert (a.contacts is None) == (b.contacts is None)
        for ca, cb in zip(a.contacts, b.contacts):
            for attr in ("normal", "frame"):
                assert np.array_equal(getattr(ca, attr), getattr(cb, attr))
            assert (ca.mu, ca.half_x, ca.half_y) == (cb.mu, cb.half_x, cb.half_y)
            assert (ca.axis_x is None and cb.axis_x is None) or np.array_equal(ca.axis_x, cb.axis_x)
        assert np.array_equal(a.Y, b.Y) and np.array_equal(a.lower, b.lower)
        if a.arms is not None:
            assert np.array_equal(a.arms.J1, b.arms.J1)
    assert R.reference_key(ps) == R.reference_key(back)
    mixed = problems.ProblemSet("mixed", [box(), box().replace(contacts=None)])
    again = problems.ProblemSet.load(mixed.save(tmp_path / "mixed.npz"))
    assert again[0].contacts is not None and again[1].contacts is None


# --- the constraints: one definition, three implementations that agree ----------------------------------

def test_caron_yaw_bounds_are_the_extremes_of_the_vertex_forces():
    """Caron et al.'s tau_min, tau_max (Proposition 2) equal the least and largest yaw torque that four
    vertex forces in four-sided pyramids |f_x|, |f_y| <= mu f_z at the rectangle's corners can give with a
    given resultant and tilting moments: an LP over the vertex forces, solved by HiGHS."""
    from scipy.optimize import linprog

    rng = np.random.default_rng(0)
    mu, X, Y = 0.6, 0.05, 0.03
    V = np.array([[X, Y, 0], [X, -Y, 0], [-X, Y, 0], [-X, -Y, 0]])
    moment = np.array([[np.cross(V[k], np.eye(3)[j]) for j in range(3)] for k in range(4)])  # (4, 3 force, 3 moment)
    A_ub = []
    for k in range(4):
        for j in (0, 1):
            for s in (1, -1):
                row = np.zeros(12)
                row[3 * k + j], row[3 * k + 2] = s, -mu
                A_ub.append(row)
    for _ in range(20):
        fz = rng.uniform(0.1, 1, 4)
        fk = np.column_stack([rng.uniform(-1, 1, 4) * mu * fz, rng.uniform(-1, 1, 4) * mu * fz, fz])
        F, T = fk.sum(0), np.cross(V, fk).sum(0)
        A_eq = np.vstack([np.tile(np.eye(3), 4), moment[:, :, 0].reshape(12), moment[:, :, 1].reshape(12)])
        tz = moment[:, :, 2].reshape(12)
        kw = dict(A_ub=A_ub, b_ub=np.zeros(len(A_ub)), A_eq=A_eq, b_eq=np.r_[F, T[:2]], bounds=[(None, None)] * 12)
        lo, hi = linprog(tz, **kw).fun, -linprog(-tz, **kw).fun
        w = np.r_[F, T]
        U = certificate.caron_rows(mu, X, Y)
        tau_min = -mu * (X + Y) * F[2] + abs(Y * F[0] - mu * T[0]) + abs(X * F[1] - mu * T[1])
        tau_max = mu * (X + Y) * F[2] - abs(Y * F[0] + mu * T[0]) - abs(X * F[1] + mu * T[1])
        assert lo == pytest.approx(tau_min, abs=1e-12) and hi == pytest.approx(tau_max, abs=1e-12)
        assert (U @ w <= 1e-12).all()  # the sum of vertex forces lies in Caron's cone


def _random_contact(draw):
    n = np.array(draw(st.lists(st.floats(-1, 1), min_size=3, max_size=3)))
    if np.linalg.norm(n) < 0.1:
        n = np.array([0.3, -0.2, 0.9])
    n = n / np.linalg.norm(n)
    mu = draw(st.floats(0.05, 2.0))
    if draw(st.booleans()):
        return Contact(n, mu)
    t = np.cross(n, [0.3, 0.5, 0.7])
    t /= np.linalg.norm(t)
    return Contact(n, mu, draw(st.floats(0.0, 0.1)), draw(st.floats(0.001, 0.1)), t)


@st.composite
def contact_wrench(draw):
    c1, c2 = _random_contact(draw), _random_contact(draw)
    p = box().replace(contacts=(c1, c2))
    f = np.array(draw(st.lists(st.floats(-50, 50), min_size=12, max_size=12)))
    for i, c in enumerate((c1, c2)):
        t1, t2, n = c.frame
        if c.is_point:
            f[6 * i + 3:6 * i + 6] = 0.0  # a point contact carries no moment
        else:
            f[6 * i + 3:6 * i + 6] *= 1e-3 * (c.half_x + c.half_y)
        if draw(st.booleans()):  # put the force into the cone's inscribed circle of the pyramid, on purpose
            fz = abs(f[6 * i + 2]) + 1.0
            angle, radius = draw(st.floats(0, 2 * np.pi)), draw(st.floats(0, 1))
            r = radius * c.mu * fz * math.cos(math.pi / 3)
            f[6 * i:6 * i + 3] = fz * n + r * (math.cos(angle) * t1 + math.sin(angle) * t2)
    return p, f, draw(st.integers(3, 16))


def _inside(G, lower, upper, f, slack):
    g = G @ f
    return bool((g <= upper + slack).all() and (g >= lower - slack).all())


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(contact_wrench())
def test_the_pyramid_is_inside_the_cone(case):
    """Every f that meets the rows of the inscribed pyramid (any number of facets from 3) meets the exact
    model: the metrics find no slip and no violation. And the methods' rows (methods.contacts) and the
    reference's (certificate.contact_rows), built apart, agree on every f clear of the boundary."""
    p, f, facets = case
    ours = contact_rows.contact_constraints(p, "pyramid", facets)
    G, lo, hi, cones = certificate.contact_rows(p, facets)
    size = 1 + np.abs(f).max()
    if _inside(ours.D, ours.lower, ours.upper, f, -1e-7 * size):
        assert _inside(G, lo, hi, f, 1e-9 * size)
    if _inside(G, lo, hi, f, -1e-7 * size):
        assert _inside(ours.D, ours.lower, ours.upper, f, 1e-9 * size)
    if _inside(ours.D, ours.lower, ours.upper, f, 1e-12 * size):
        m = contact_metrics.contact_conditions(problems.ProblemSet("one", [p]), f[None])
        assert m["ok"][0] and not m["slip"][0] and m["viol_contact"][0] <= 1e-9 * size
        G_exact, lo_exact, hi_exact, cones_exact = certificate.contact_rows(p)
        assert _inside(G_exact, lo_exact, hi_exact, f, 1e-9 * size)
        v = cones_exact @ f
        assert (np.hypot(v[:, 1], v[:, 2]) <= v[:, 0] + 1e-9 * size).all()


@settings(max_examples=12, deadline=None)
@given(st.floats(0.2, 2.0))
def test_the_squeeze_scales_as_one_over_mu(mu):
    """For the static palms the least squeeze is m g / (2 mu) whatever mu: the exact SOCP (qp-cvxpy) and
    the pyramid (s-inverse-qp; the weight lies on a vertex of it) both find it."""
    p = box(mu)
    for key in ("qp-cvxpy", "s-inverse-qp"):
        sol = methods.get(key).solve(p)
        assert sol.status == "solved"
        assert sol.f[0] * mu == pytest.approx(9.81, rel=1e-6)


# --- the reference's certificate and its findings ------------------------------------------------------

def test_the_conic_kkt_check_rejects_a_perturbed_optimum():
    ps = problems.get_set("palms")
    ref = R.get_reference(ps)
    for i, p in enumerate(ps):
        if ref.verdict[i] != "optimal":
            continue
        assert R.check_kkt(p, ref.f[i]).ok
        d = p.N[:, 0] / np.abs(p.N[:, 0]).max()  # along the null space of L: L f = Y still holds
        assert not R.check_kkt(p, ref.f[i] + 1e-4 * d).ok
        assert R.check_kkt(p, ref.pyramid_f[i], facets=R.PYRAMID_FACETS).ok


def test_clarabel_stops_short_of_the_optimum_and_the_reference_polishes():
    """Finding: clarabel's SOCP answers on palms-random stop inside the cones, up to 4.9e-6 N from the
    optimum at tolerances 1e-12 (and AlmostSolved on a fifth), so the reference polishes them by Newton
    steps on their active set before the certificate; the polished answer passes it."""
    ps = contact_set("palms-random")
    worst = 0.0
    for p in ps:
        w, L, Y = np.asarray(p.weights), np.asarray(p.L), np.asarray(p.Y)
        rows = certificate.limit_rows(p)
        status, f = contact_reference.socp(w, L, Y, rows, "clarabel")
        if f is None:
            continue
        g = contact_reference.polish(w, L, Y, rows, f)
        assert R.check_kkt(p, g).ok or not R.check_kkt(p, f).ok
        worst = max(worst, float(np.abs(g - f).max()))
    assert 1e-7 < worst < 1e-4


def test_scs_does_not_converge_at_the_friction_threshold():
    """Finding: at mu = mu* (1 + 1e-6) SCS (eps 1e-11) stops at its iteration limit, "solved (inaccurate)";
    the reference rests on clarabel and the certificate there, and says so."""
    ps = problems.get_set("slip")
    i = next(k for k, p in enumerate(ps) if p.name == "static-2kg" and p.sweep == 1.000001)
    p = ps[i]
    status, f = contact_reference.socp(np.asarray(p.weights), np.asarray(p.L), np.asarray(p.Y),
                                       certificate.limit_rows(p), "scs")
    assert f is None and "inaccurate" in status
    ref = R.get_reference(ps)
    assert ref.verdict[i] == "optimal" and "certified by clarabel" in ref.note[i]


def test_dependent_equalities_of_two_point_contacts_are_left_out():
    """Finding: with two point contacts, L f = Y and n_1 = n_2 = 0 have rank 11 (no moment about the line
    through the contacts). Passed as they are, quadprog stops with "constraints are inconsistent" on such
    a consistent system (on 142 of the 250 point-contact instances of the default palms-random); the
    reference and qp-qpsolvers leave the dependent row out after checking consistency, and then solve."""
    import quadprog

    ps = contact_set("palms-random")
    wrong = points = 0
    for p in ps:
        if not p.contacts[0].is_point:
            continue
        points += 1
        rows = certificate.limit_rows(p, facets=8)
        w, L, Y = np.asarray(p.weights), np.asarray(p.L), np.asarray(p.Y)
        eq = rows.equal
        keep, consistent = certificate.independent_equalities(L, Y, rows.G[eq], rows.lower[eq])
        assert len(keep) == 5 and consistent
        up, lo = np.isfinite(rows.upper) & ~eq, np.isfinite(rows.lower) & ~eq
        C = np.hstack([L.T, rows.G[eq].T, -rows.G[up].T, rows.G[lo].T])
        b = np.concatenate([Y, rows.lower[eq], -rows.upper[up], rows.lower[lo]])
        try:
            quadprog.solve_qp(np.diag(w), np.zeros(12), C, b, 6 + int(eq.sum()))
        except ValueError as exc:
            assert "inconsistent" in str(exc)
            if certificate._solve_quadprog(w, L, Y, rows)[0] == "optimal":
                wrong += 1
    assert points and wrong >= 1


def _quadprog_in_child(args, conn):  # pragma: no cover - runs in a forked child
    conn.send(certificate._solve_quadprog(*args)[0])


def _vertical_patches(p):
    """p with the flange squares of dual-ur5-palms turned so that their x axis is the box's vertical."""
    from ldbench.problems.sets import dual_ur5_palms as ur5

    R = np.asarray(p.extra["box_pose"])[:3, :3]
    mu = p.contacts[0].mu
    return p.replace(contacts=(Contact(R[:, 0], mu, ur5.PATCH, ur5.PATCH, R[:, 2]),
                               Contact(-R[:, 0], mu, ur5.PATCH, ur5.PATCH, R[:, 2])))


@pytest.mark.slow
def test_quadprog_cycles_on_a_pyramid_qp_of_the_arm_set():
    """Finding: with the flange squares of dual-ur5-palms upright the weight lies on an edge of the 8-sided
    pyramid, and at 10 Hz, t = 0.4 s, quadprog (Goldfarb-Idnani) never returns on that pyramid QP with the
    reference's row order (a degenerate vertex of facet and patch rows; at 50 Hz qp-qpsolvers' own order
    hung at t = 0.56 s too, and the serial timing phase has no way to stop it). The reference runs quadprog
    with a time limit on contact rows and certifies DAQP's answer alone there; the set turns its squares by
    15 degrees, so that the default run meets no such vertex."""
    p = _vertical_patches(contact_set("dual-ur5-palms")[4])
    args = (np.asarray(p.weights), np.asarray(p.L), np.asarray(p.Y), certificate.limit_rows(p, facets=8))
    ctx = multiprocessing.get_context("fork")
    receive, send = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_quadprog_in_child, args=(args, send), daemon=True)
    child.start()
    returned = receive.poll(3.0)
    child.kill()
    child.join()
    assert not returned
    ref = R.compute_reference(problems.ProblemSet("upright", [p]))
    assert ref.pyramid_verdict[0] == "optimal" and "certified by daqp" in ref.pyramid_note[0]


# --- the contract and the export ------------------------------------------------------------------------

class _ClaimsContacts(methods.Method):
    """pinv that claims the capability contacts: it never squeezes."""

    name, summary = "claims-contacts", "pinv claiming contacts"
    capabilities = frozenset({"contacts"})

    def solve(self, p):
        return methods.get("pinv").solve(p)


def test_check_method_catches_a_method_that_claims_contacts_and_slips():
    results = {r.name: r for r in run_contract(_ClaimsContacts)}
    assert results["contacts"].outcome == "fail" and "friction cone" in results["contacts"].message
    ok = {r.name: r for r in run_contract("s-inverse-qp")}
    assert ok["contacts"].outcome == "pass"
    assert {r.name: r for r in run_contract("pinv")}["contacts"].outcome == "skip"


def test_qp_export_reproduces_both_references(tmp_path):
    """``ldbench export palms --format qp``: the exported QP is the pyramid reference's; without the facet
    rows and with the exported cones it is the exact SOCP (solved here with clarabel directly)."""
    import clarabel
    import quadprog
    import scipy.sparse as sp

    from ldbench.bench.cli.export import qp_arrays

    ps = problems.get_set("palms")
    ref = R.get_reference(ps)
    d = qp_arrays(ps)
    for k in np.flatnonzero(ref.optimal):
        finite = np.isfinite(d["h"][k])
        keep = finite & ~d["friction"][k]
        G, h = d["G"][k], d["h"][k]
        C = np.hstack([d["A"][k].T, -G[finite].T])
        x = quadprog.solve_qp(d["P"][k], -d["q"][k], C, np.r_[d["b"][k], -h[finite]], 6)[0]
        np.testing.assert_allclose(x, ref.pyramid_f[k], atol=1e-8)
        A = np.vstack([d["A"][k], G[keep], *[-c for c in d["cones"][k]]])
        b = np.concatenate([d["b"][k], h[keep], np.zeros(6)])
        cones = [clarabel.ZeroConeT(6), clarabel.NonnegativeConeT(int(keep.sum())), clarabel.SecondOrderConeT(3),
                 clarabel.SecondOrderConeT(3)]
        s = clarabel.DefaultSettings()
        s.verbose = False
        sol = clarabel.DefaultSolver(sp.triu(sp.csc_matrix(d["P"][k])).tocsc(), d["q"][k], sp.csc_matrix(A), b,
                                     cones, s).solve()
        np.testing.assert_allclose(np.array(sol.x), ref.f[k], atol=1e-5)


def test_invariance_carries_the_contacts():
    """Units, arm exchange and world rotation move the contacts with the instance: the methods' answers
    map back to the same f (the pyramid of a point contact turns with the world)."""
    from ldbench.bench.grade import invariance

    ps = problems.get_set("palms")
    for key in ("qp-cvxpy", "qp-osqp", "s-inverse-qp", "qp-qpsolvers[solver=quadprog]"):
        frame = invariance.check_method(methods.get(key), ps, sample=8)
        assert (frame["n_status_changed"] == 0).all(), key
        assert (frame[["max_rel_force", "max_rel_torque"]].max(axis=1) <= 1e-6).all(), (key, frame)


def test_solver_output_from_c_does_not_reach_the_terminal(capfd):
    """SCS prints some outcomes ("could not determine problem status") from C even with verbose=False; the
    reference computes in the run's process, so its conic solves run with file descriptor 1 on devnull."""
    import os

    with certificate.native_stdout_silenced():
        os.write(1, b"ERROR: could not determine problem status.\n")
    os.write(1, b"after\n")
    assert capfd.readouterr().out == "after\n"
