"""Grading in array form keeps every bit: ``metrics.evaluate_arrays`` against a plain implementation of the
same definitions (per-instance loops, numpy's reductions, every part recomputed per call), on every default
set, made from instances and from arrays, with the answers of several methods and of hand-made edge cases.

Also: grading a set made from arrays makes no instance view, and the parts kept per set are the ones a
fresh computation gives."""

import pickle

import numpy as np
import pytest

from ldbench import methods, problems
from ldbench.bench.grade import contact_metrics, metrics, set_parts
from ldbench.methods import BatchSolution
from ldbench.problems.sets import units as units_set

FORCE, TORQUE = metrics.FORCE, metrics.TORQUE
TOL = metrics.LIMIT_ABS_TOL, metrics.LIMIT_REL_TOL


# --- the plain implementation ------------------------------------------------------------------------------

def _inf_norm(a):
    return np.abs(a).max(axis=-1)


def _box(f, lower, upper, idx):
    a, r = TOL
    with np.errstate(invalid="ignore"):
        below, above = lower[:, idx] - f[:, idx], f[:, idx] - upper[:, idx]
        excess = np.maximum(np.maximum(below, above), 0.0)
        ok = (below <= a + r * np.abs(lower[:, idx])) & (above <= a + r * np.abs(upper[:, idx]))
    return excess.max(axis=1), ok.all(axis=1)


def _joint_metrics(pset, f):
    a, rel = TOL
    n = len(pset)
    viol, ratio, effort, ok = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan), np.ones(n, dtype=bool)
    groups = {}
    for i, p in enumerate(pset):
        groups.setdefault(None if p.arms is None else p.arms.dofs, []).append(i)
    for dofs, idx in groups.items():
        if dofs is None:
            continue
        idx = np.asarray(idx)
        sub = pset if len(idx) == n else pset[idx]
        ex, ra, oks = [], [], []
        effort[idx] = 0.0
        for arm, part in ((1, slice(0, 6)), (2, slice(6, 12))):
            tau = sub.arm_array(f"bias{arm}") + np.einsum("nji,nj->ni", sub.arm_array(f"J{arm}"), f[idx, part])
            tau_max = sub.arm_array(f"tau_max{arm}")
            with np.errstate(invalid="ignore"):
                excess = np.abs(tau) - tau_max
                ex.append(np.maximum(excess, 0.0).max(axis=1))
                ra.append((np.abs(tau) / tau_max).max(axis=1))
                oks.append((excess <= a + rel * tau_max).all(axis=1))
                effort[idx] += ((tau / tau_max) ** 2).sum(axis=1)
        viol[idx], ratio[idx], ok[idx] = np.maximum(*ex), np.maximum(*ra), oks[0] & oks[1]
    return viol, ratio, effort, ok


def _box_utilisation(f, lower, upper):
    a, r = TOL
    with np.errstate(invalid="ignore", divide="ignore"):
        up = np.where(np.isfinite(upper) & (upper > 0), f / upper, -np.inf)
        lo = np.where(np.isfinite(lower) & (lower < 0), f / lower, -np.inf)
        broken_up = np.isfinite(upper) & (upper <= 0) & (f - upper > a + r * np.abs(upper))
        broken_lo = np.isfinite(lower) & (lower >= 0) & (lower - f > a + r * np.abs(lower))
    util = np.maximum(np.maximum(up, lo).max(axis=1), 0.0)
    util = np.where((broken_up | broken_lo).any(axis=1), np.inf, util)
    bounded = (np.isfinite(lower) | np.isfinite(upper)).any(axis=1)
    return np.where(bounded & np.isfinite(f).all(axis=1), util, np.nan)


def _link_frame(pset):
    d = pset.r1 - pset.r2
    dist = np.linalg.norm(d, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[:, None]
    u[dist <= metrics.SQUEEZE_MIN_DISTANCE] = np.nan
    axis = np.eye(3)[np.argmin(np.abs(np.nan_to_num(u)), axis=1)]
    with np.errstate(invalid="ignore"):
        e1 = axis - np.einsum("ni,ni->n", axis, u)[:, None] * u
        e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return np.stack([u, e1, np.cross(u, e1)], axis=1)


def _skew(v):
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return S - np.swapaxes(S, -1, -2)


def _motion_part(pset, f):
    n = len(pset)
    key = problems.instance.VIRTUAL_MASS_SHARE
    d1 = np.array([float(p.extra[key].reshape(-1)[0]) if key in p.extra else 0.5 for p in pset])
    M = np.zeros((n, 12, 12))
    for d, sl in ((d1, slice(0, 6)), (1.0 - d1, slice(6, 12))):
        block = np.zeros((n, 6, 6))
        block[:, :3, :3] = (d * pset.mass)[:, None, None] * np.eye(3)
        block[:, 3:, 3:] = d[:, None, None] * pset.inertia
        M[:, sl, sl] = block
    R = _link_frame(pset)
    R = np.where(np.isfinite(R), R, np.eye(3))
    S = _skew((pset.r1 - pset.r2) / 2.0)
    G = np.zeros((n, 6, 12))
    for sl, sign in ((slice(0, 6), -1.0), (slice(6, 12), 1.0)):
        block = np.zeros((n, 6, 6))
        block[:, :3, :3], block[:, 3:, :3], block[:, 3:, 3:] = R, sign * (R @ S), R
        G[:, :, sl] = block
    GM = G @ M
    A = GM @ np.swapaxes(G, 1, 2)
    scale = 1.0 / np.sqrt(np.einsum("nii->ni", A))
    As = A * scale[:, :, None] * scale[:, None, :]
    b = np.einsum("nij,nj->ni", G, f) * scale
    lam = np.linalg.solve(As, b[..., None])[..., 0] * scale
    return np.einsum("nji,nj->ni", GM, lam)


def _internal_columns(pset, f, w1, w2):
    norm = lambda a: np.linalg.norm(a, axis=1)  # noqa: E731
    h = (w2 - w1) / 2.0
    out = {"vs_force": norm(h[:, :3]), "vs_torque": norm(h[:, 3:])}
    fi = f - _motion_part(pset, f)
    out["ns_force"] = np.maximum(norm(fi[:, 0:3]), norm(fi[:, 6:9]))
    out["ns_torque"] = np.maximum(norm(fi[:, 3:6]), norm(fi[:, 9:12]))
    half = (pset.r1 - pset.r2) / 2.0
    F1, n1, F2, n2 = fi[:, 0:3], fi[:, 3:6], fi[:, 6:9], fi[:, 9:12]
    l_F = (F2 - F1) / 2.0
    l_n = (n2 + np.cross(half, F2) - n1 + np.cross(half, F1)) / 2.0
    frame = _link_frame(pset)
    c = np.concatenate([np.einsum("nij,nj->ni", frame, l_F), np.einsum("nij,nj->ni", frame, l_n)], axis=1)
    out.update(vl_tension=c[:, 0], vl_shear=norm(c[:, 1:3]), vl_torsion=np.abs(c[:, 3]), vl_bending=norm(c[:, 4:6]))
    d = pset.r1 - pset.r2
    dist = norm(d)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = d / dist[:, None]
        squeeze = np.einsum("ni,ni->n", f[:, 0:3] - f[:, 6:9], u) / 2.0
    out["squeeze"] = np.where(dist > metrics.SQUEEZE_MIN_DISTANCE, squeeze, np.nan)
    return out


def plain_evaluate(pset, batch, reference, method):
    """The metric columns as defined, computed the plain way (nothing kept between calls)."""
    n, f, status = len(pset), batch.f, np.asarray(batch.status).astype(str)
    units = units_set.length_units(pset)
    if units is not None:
        pset, f = units_set.in_si(pset), units_set.to_si(f, units)
        reference = metrics.dataclasses.replace(
            reference, f=units_set.to_si(reference.f, units),
            pyramid_f=None if reference.pyramid_f is None else units_set.to_si(reference.pyramid_f, units))
    L1, L2, Y, lower, upper = pset.L1, pset.L2, pset.Y, pset.lower, pset.upper
    w1, w2 = np.einsum("nij,nj->ni", L1, f[:, :6]), np.einsum("nij,nj->ni", L2, f[:, 6:])
    r = w1 + w2 - Y
    out = {"res_force": _inf_norm(r[:, :3]), "res_torque": _inf_norm(r[:, 3:])}
    out["residual"] = np.maximum(out["res_force"] / np.maximum(1.0, _inf_norm(Y[:, :3])),
                                 out["res_torque"] / np.maximum(1.0, _inf_norm(Y[:, 3:])))
    out["viol_force"], force_ok = _box(f, lower, upper, FORCE)
    out["viol_torque"], torque_ok = _box(f, lower, upper, TORQUE)
    out["viol_joint"], out["tau_ratio"], out["tau_effort"], joint_ok = _joint_metrics(pset, f)
    limited = np.array([p.has_torque_limits for p in pset])
    out["utilisation"] = np.fmax(_box_utilisation(f, lower, upper), np.where(limited, out["tau_ratio"], np.nan))
    box_ok, finite = force_ok & torque_ok, np.isfinite(f).all(axis=1)
    contact = contact_metrics.contact_conditions(pset, f, *TOL)
    contact_ok = contact.pop("ok")
    out.update(contact)
    out["within_limits"] = box_ok & joint_ok & contact_ok & finite
    out.update(_internal_columns(pset, f, w1, w2))
    yf2 = np.einsum("ni,ni->n", Y[:, :3], Y[:, :3])
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.einsum("ni,ni->n", w1[:, :3], Y[:, :3]) / yf2
    out["share1"] = np.where(np.sqrt(yf2) > metrics.SHARE_MIN_FORCE, share, np.nan)
    out["cost"] = 0.5 * np.einsum("ni,ni->n", pset.weights, f * f)
    has_limits = np.array([p.has_limits for p in pset])
    out.update(contact_metrics.reference_columns(pset, out["normal_force"], reference))
    ref = reference.for_method(method)
    optimal = ref.verdict == "optimal"
    with np.errstate(invalid="ignore"):
        gap = (out["cost"] - ref.cost) / np.maximum(ref.cost, metrics.REF_GAP_FLOOR)
        diff = f - ref.f
    out["ref_gap"] = np.where(optimal, gap, np.nan)
    out["ref_dist_force"] = np.where(optimal, _inf_norm(diff[:, FORCE]), np.nan)
    out["ref_dist_torque"] = np.where(optimal, _inf_norm(diff[:, TORQUE]), np.nan)
    caps = frozenset(getattr(method, "capabilities", ()) or ())
    with np.errstate(invalid="ignore"):
        claimed_ok = (out["residual"] <= metrics.RESIDUAL_TOL) & finite
    for cap, ok in (("force_limits", box_ok), ("torque_limits", joint_ok), ("contacts", contact_ok)):
        if cap in caps:
            claimed_ok &= ok
    solved, infeasible = status == "solved", status == "infeasible"
    out["honest"] = (solved & claimed_ok) | (infeasible & (ref.verdict == "infeasible"))
    out["lie"] = (solved & ~claimed_ok) | (infeasible & (optimal | ~has_limits))
    return {c: np.asarray(out[c], dtype=t) for c, t in metrics.METRIC_COLUMNS.items()}


# --- the cases ------------------------------------------------------------------------------------------------

def same_bits(a, b) -> bool:
    """Equal arrays: the same bits where not NaN (so +0.0 differs from -0.0), NaN in the same places."""
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind != "f":
        return bool((a == b).all())
    nan = np.isnan(a)
    return bool((nan == np.isnan(b)).all() and (a[~nan].view(np.uint64) == b[~nan].view(np.uint64)).all())


def edge_answers(pset, f):
    """Answers that reach every branch: exact zeros of both signs, a NaN row, infinite and huge components,
    answers on the bounds."""
    n = len(pset)
    rng = np.random.default_rng(7)
    g = np.array(f, dtype=float)
    g[rng.uniform(size=g.shape) < 0.2] = 0.0
    g[rng.uniform(size=g.shape) < 0.2] = -0.0
    g[::7] = 0.0
    g[1::7] = -0.0
    g[2::11] = np.nan
    g[3::13, 4] = np.inf
    on_bound = np.where(np.isfinite(pset.upper), pset.upper, g)
    g[5::9] = on_bound[5::9]
    g[6::9] = np.where(np.isfinite(pset.lower), pset.lower, g)[6::9]
    status = np.array(["solved", "infeasible", "failed", "solved", "error"] * n)[:n]
    return BatchSolution(g, status.astype(object))


def synthetic_reference(pset, f):
    """A reference with every verdict (the metrics need its arrays, not its certificate)."""
    n = len(pset)
    verdict = np.array(["optimal", "optimal", "infeasible", "flagged"] * n)[:n]
    good = verdict == "optimal"
    rf = np.where(good[:, None], np.nan_to_num(f, nan=1.0, posinf=2.0) * 1.0001, np.nan)
    cost = np.where(good, 0.5 * (pset.weights * rf * rf).sum(axis=1), np.nan)
    cost[::5] = 0.0
    kw = {}
    if pset.has_contacts:
        kw = dict(pyramid_verdict=verdict[::-1].copy(), pyramid_f=rf[::-1].copy(), pyramid_cost=cost[::-1].copy(),
                  grip_min=np.abs(np.nan_to_num(rf[:, 2])) + 1.0, pyramid_facets=8)
    return metrics.ReferenceArrays(verdict, rf, cost, **kw)


class _Pyramid:
    name, capabilities = "pyramid", frozenset({"force_limits", "torque_limits", "contacts"})

    def contact_facets(self):
        return 8


METHODS = ("s-inverse", "pinv", "s-inverse-qp")


def as_arrays(pset):
    return problems.ProblemSet.from_arrays(pset.name, pset.to_columns(), pset.options, pset.meta)


@pytest.fixture(scope="module")
def default_sets():
    return {name: problems.get_set(name) for name in problems.default_sets()}


@pytest.mark.parametrize("name", problems.default_sets())
def test_every_column_keeps_its_bits_on_every_default_set(default_sets, name):
    base = default_sets[name]
    if len(base) > 400:
        base = base[np.linspace(0, len(base) - 1, 400).astype(int)]
    forms = {"given": base, "arrays": as_arrays(base) if base.columns is None else base,
             "instances": problems.ProblemSet(base.name, list(base), base.options, base.meta)}
    answers = [(methods.get(m), methods.get(m).solve_batch(base)) for m in METHODS]
    answers.append((_Pyramid(), edge_answers(base, answers[0][1].f)))
    reference = synthetic_reference(base, answers[1][1].f)
    for form, pset in forms.items():
        pset = pickle.loads(pickle.dumps(pset))  # as a worker gets it
        for method, sol in answers:
            for ref in (reference, None):
                got = metrics.evaluate_arrays(pset, sol, ref, method)
                want = plain_evaluate(pset, sol, ref if ref is not None else _no_reference(len(pset)), method)
                bad = [c for c in metrics.METRIC_COLUMNS if not same_bits(got[c], want[c])]
                assert not bad, f"{name} ({form}), {method.name}, reference={ref is not None}: {bad}"


def _no_reference(n):
    return metrics.ReferenceArrays(np.full(n, "none"), np.full((n, 12), np.nan), np.full(n, np.nan))


def test_grading_a_set_made_from_arrays_makes_no_instance_view():
    blob = pickle.dumps(problems.get_slice("random", 0, 300, size=300))
    pset = pickle.loads(blob)
    sol = methods.get("s-inverse-qp").solve_batch(pickle.loads(blob))
    metrics.evaluate_arrays(pset, sol, synthetic_reference(pset, sol.f), methods.get("s-inverse-qp"))
    metrics.internal_loading(pset, sol.f)
    assert all(v is None for v in pset._root[1])


def test_kept_parts_are_read_only_and_belong_to_their_set():
    pset = problems.get_slice("random", 0, 50, size=50)
    sol = methods.get("pinv").solve_batch(pset)
    first = metrics.evaluate_arrays(pset, sol)
    kept = set_parts.parts(pset)
    assert {"motion", "link_frame", "box"} <= set(kept)
    assert not kept["motion"][0].flags.writeable
    other = problems.get_slice("random", 50, 100, size=100)
    assert set_parts.parts(other) is not kept  # another set starts afresh
    again = metrics.evaluate_arrays(pset, sol)
    assert all(same_bits(first[c], again[c]) for c in first)
    set_parts.clear()
    assert set_parts.parts(pset) == {}


@pytest.mark.parametrize("width", [3, 6, 12])
def test_row_max_is_numpys_reduction_bit_for_bit_signed_zeros_included(width):
    # numpy's reduction and a running maximum settle a tie of +0.0 and -0.0 differently on some rows (12 wide)
    rng = np.random.default_rng(width)
    a = rng.choice([0.0, -0.0, -1.0, 2.5, np.nan], p=[0.4, 0.4, 0.1, 0.05, 0.05], size=(4000, width))
    assert same_bits(metrics._row_max(a), a.max(axis=1))
    assert same_bits(metrics._row_max(np.abs(a), signed_zeros=False), np.abs(a).max(axis=1))
    cols = np.arange(0, width, 2)
    assert same_bits(metrics._row_max(a, True, cols), a[:, cols].max(axis=1))
    b = rng.uniform(size=(50, width)) < 0.5
    assert same_bits(metrics._row_all(b), b.all(axis=1)) and same_bits(metrics._row_any(b), b.any(axis=1))


def test_bounds_that_are_zero_or_exclude_zero_keep_their_bits():
    # zero bounds of both signs (where -0.0 can reach a maximum) and bounds that exclude 0 (utilisation inf)
    base = problems.get_slice("random", 0, 120, size=120)
    cols = {k: v for k, v in base.to_columns().items()}
    lower, upper = np.array(cols["lower"]), np.array(cols["upper"])
    lower[::3, 2], upper[1::3, 7] = -0.0, 0.0
    lower[2::5, 8] = 0.5 * np.minimum(upper[2::5, 8], 1.0)
    upper[3::5, 1] = -0.5 * np.minimum(-lower[3::5, 1], 1.0)
    cols.update(lower=lower, upper=upper)
    pset = problems.ProblemSet.from_arrays("bounds", cols)
    for m in METHODS:
        sol = methods.get(m).solve_batch(base)
        for answers in (sol, edge_answers(pset, sol.f)):
            ref = synthetic_reference(pset, sol.f)
            got, want = metrics.evaluate_arrays(pset, answers, ref, methods.get(m)), plain_evaluate(pset, answers, ref, methods.get(m))
            assert not [c for c in got if not same_bits(got[c], want[c])]
    assert np.isinf(got["utilisation"]).any() and (got["viol_force"] == 0).any()


def test_kept_parts_stay_within_their_byte_budget(monkeypatch):
    monkeypatch.setattr(set_parts, "KEEP_BYTES", 1)
    sets = [problems.get_slice("random", 0, 40, size=40), problems.get_slice("random", 0, 40, size=40)]
    sol = methods.get("pinv").solve_batch(sets[0])
    for s in sets:
        metrics.evaluate_arrays(s, sol)
    assert len(set_parts._CACHE) == 1  # only the set graded last
