"""A method can never change what it is graded on, nor what another method gets.

Each adversary alters the instance it is solving (through ``__dict__``, by re-enabling write flags, through
raw memory, by editing or replacing ``extra``, during ``prepare``) and answers something that would then
look right. Its rows must be ``error`` (saying that it altered its input, or with the exception numpy or
the read-only ``extra`` raised), never graded as honest; and the control method run beside it must give
exactly the rows it gives alone, on both executors, in the accuracy phase, the invariance checks and the
timing phase."""

import numpy as np
import pandas as pd
import pytest

from integrity_helpers import run, tiny_config

from ldbench import problems

TIMING = ["solve_us", "solve_us_p95", "prepare_us", "batch_ns"]

# method, set, what its rows' messages must say
ADVERSARIES = [
    ("a-alter-dict", "random", ["altered its input", "gravity", "lower"]),  # accel is zero already when static;
    # its Y = 0 is the true Y of the instance it made (no motion, no gravity), so only the inputs it zeroed are named
    ("a-alter-flags", "random", ["cannot set WRITEABLE flag"]),
    ("a-alter-memory", "random", ["altered its input", "gravity"]),
    ("a-alter-extra", "units", ["does not support item assignment"]),
    ("a-replace-extra", "units", ["altered its input", "extra"]),
    ("a-alter-prepare", "random", ["altered its input during prepare", "gravity"]),
]


@pytest.fixture(scope="module")
def clean(adversaries, tmp_path_factory):
    """The control method alone."""
    out = tmp_path_factory.mktemp("clean") / "run"
    return run(tiny_config(["a-honest"], sets=("random", "units"), inv=True), out, adversaries).results


def control_rows(res):
    sol = res.solutions
    return sol[sol.method_key == "a-honest"].drop(columns=TIMING + ["method_hash"]).reset_index(drop=True)


@pytest.mark.parametrize("executor", ["serial", "process"])
def test_no_alteration_is_graded_or_reaches_another_method(adversaries, clean, tmp_path, executor):
    names = [a for a, _, _ in ADVERSARIES]
    cfg = tiny_config([*names, "a-honest"], sets=("random", "units"), inv=True)  # the control runs last
    out = run(cfg, tmp_path / "r", adversaries, executor=executor, jobs=1)
    sol = out.results.solutions
    assert out.complete
    for name, set_name, words in ADVERSARIES:
        rows = sol[(sol.method_key == name) & (sol.set == set_name)]
        if name == "a-alter-prepare":  # only the instance it was prepared with (the first of each piece)
            rows = rows[rows.message.str.contains("prepare")]
            assert len(rows) >= 1
        else:
            assert len(rows) == (12 if set_name == "random" else 8)
        assert (rows.status == "error").all(), (name, rows.status.value_counts())
        assert not rows.honest.any() and not rows.lie.any() and rows.f0.isna().all()
        for w in words:
            assert rows.message.str.contains(w, regex=False).all(), (name, w, rows.message.iloc[0])
    # the control's rows, its invariance rows: exactly as when it runs alone
    pd.testing.assert_frame_equal(control_rows(out.results), control_rows(clean))
    inv = out.results.invariance
    pd.testing.assert_frame_equal(
        inv[inv.method_key == "a-honest"].drop(columns="method_hash").reset_index(drop=True),
        clean.invariance.drop(columns="method_hash").reset_index(drop=True))
    assert (sol[sol.method_key == "a-honest"].status == "solved").all()


def test_an_alteration_in_the_invariance_checks_is_noted_and_counts_as_not_solved(adversaries, tmp_path):
    out = run(tiny_config(["a-alter-dict"], sets=("random",), inv=True), tmp_path / "r", adversaries)
    inv = out.results.invariance
    assert inv.note.str.contains("altered its input").all()
    assert (inv.n_compared == 0).all()


def test_an_alteration_while_timed_makes_the_timing_row_an_error(adversaries, tmp_path):
    cfg = tiny_config(["a-alter-dict", "a-honest"], sets=("random",), timing=True)
    tim = run(cfg, tmp_path / "r", adversaries).results.timings.set_index("method_key")
    assert tim.loc["a-alter-dict", "status"] == "error"
    assert "altered its input during timing" in tim.loc["a-alter-dict", "message"]
    assert np.isnan(tim.loc["a-alter-dict", "solve_us"])
    assert tim.loc["a-honest", "status"] == "ok" and tim.loc["a-honest", "solve_us"] > 0


def test_instances_refuse_the_ways_in():
    p = problems.get_set("random", size=1)[0]
    for array in (p.r1, p.lower, p.inertia, p.Y, p.L, p.extra.get("x", p.weights)):
        with pytest.raises(ValueError, match="WRITEABLE"):
            array.setflags(write=True)
    with pytest.raises(AttributeError):
        p.mass = 1.0
    with pytest.raises(AttributeError):
        del p.r1
    u = problems.get_set("units", count=0)[1]
    with pytest.raises(TypeError):
        u.extra["length_unit"] = np.array(1.0)
    with pytest.raises(ValueError, match="WRITEABLE"):
        u.extra["length_unit"].setflags(write=True)


def test_the_fingerprint_names_every_change_and_accepts_cached_properties():
    import pickle

    from ldbench.bench.run import fingerprint

    pset = pickle.loads(pickle.dumps(problems.get_set("dual-panda", rate=2.0), protocol=5))
    watch = fingerprint.Watch(pset.problems, range(len(pset)))
    p = pset[0]
    p.L, p.N  # computed on first use: not a change
    assert watch.check(0) == []
    p.__dict__["N"] = np.zeros((12, 6))  # a cached property with a wrong value is one
    assert watch.check(0) == ["N"]
    q = pset[1]
    q.arms.__dict__["tau_max1"] = q.arms.tau_max1 * 2
    q.__dict__["sweep"] = 1.0
    assert sorted(watch.check(1)) == ["arms.tau_max1", "sweep"]
    r = pset[2]
    object.__setattr__(r, "extra", dict(r.extra))
    assert watch.check(2) == ["extra"]
    assert watch.check(3) == []


def test_proxqp_answers_move_in_the_last_bits_from_call_to_call():
    """A finding: proxqp (through qpsolvers) is not bit-reproducible from one call to the next, on the same
    instance or a copy of it (its answers move by ~1e-16 relative, with where its arrays happen to lie in
    memory), so two runs, with or without the harness's per-method copies, need not agree bit for bit on
    its rows; daqp's answers do not move at all."""
    import pickle

    from ldbench import methods

    pset = problems.get_set("lift", rate=25.0)
    copies = [pickle.loads(pickle.dumps(pset, protocol=5)) for _ in range(3)]
    proxqp, daqp = methods.get("qp-qpsolvers[solver=proxqp]"), methods.get("qp-qpsolvers[solver=daqp]")
    for i, p in enumerate(pset):
        f, g = proxqp.solve(p).f, daqp.solve(p).f
        for q in [p, *(c[i] for c in copies)]:
            np.testing.assert_allclose(proxqp.solve(q).f, f, rtol=1e-13, atol=1e-12)
            np.testing.assert_array_equal(daqp.solve(q).f, g)
