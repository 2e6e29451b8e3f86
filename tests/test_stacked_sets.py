"""Sets as stacked arrays: the same instances bit for bit, the same rules and messages, pieces that are
cuts of the whole, views that cannot be changed."""

import pickle

import numpy as np
import pytest

from ldbench import problems
from ldbench.bench.run.fingerprint import fingerprint
from ldbench.problems import LoadProblem, ProblemError, ProblemSet
from ldbench.problems.sets import box_inertia, rng_for
from ldbench.problems.sets import random as random_module

CACHED = {"L1", "L2", "L", "Y", "N"}


def state(p) -> list:
    """The fingerprint of an instance without the quantities it caches on first use, by field name (a
    saved set lists ``extra`` in the order of its names)."""
    return sorted(item for item in fingerprint(p) if item[0].split("[")[0] not in CACHED)


def random_one_by_one(size: int) -> list[LoadProblem]:
    """The ``random`` set as the per-instance recipe makes it: one validated ``LoadProblem`` at a time."""
    rng = rng_for("random", {"size": size})
    G = random_module.G
    out = []
    for k in range(size):
        mass = rng.uniform(1.0, 20.0)
        dims = rng.uniform(0.1, 1.0, 3)
        R = random_module.random_rotation(rng)
        axis = int(rng.integers(3))
        others = [j for j in range(3) if j != axis]
        grasps = []
        for side in (-1.0, 1.0):
            p = np.zeros(3)
            p[axis] = side * dims[axis] / 2
            p[others] = rng.uniform(-0.3, 0.3, 2) * dims[others]
            grasps.append(R @ p)
        moving = rng.uniform() >= random_module.STATIC_FRACTION
        motion = {}
        if moving:
            motion = {"accel": rng.normal(0.0, 1.5, 3), "omega": rng.normal(0.0, 1.0, 3), "alpha": rng.normal(0.0, 2.0, 3)}
        r1, r2 = -grasps[0], -grasps[1]
        u = rng.uniform(0.4, 1.4, 2)
        v = rng.uniform(0.05, 0.8, 2)
        bound = np.concatenate([
            np.full(3, u[0] * mass * G), np.full(3, v[0] * mass * G * np.linalg.norm(r1)),
            np.full(3, u[1] * mass * G), np.full(3, v[1] * mass * G * np.linalg.norm(r2)),
        ])
        out.append(LoadProblem(mass=mass, inertia=R @ box_inertia(mass, dims) @ R.T, r1=r1, r2=r2, **motion,
                               lower=-bound, upper=bound, set="random", name=f"random-{k:05d}",
                               family="moving" if moving else "static"))
    return out


def test_random_from_arrays_is_the_per_instance_recipe_bit_for_bit():
    s = problems.get_set("random", size=300)
    assert s.columns is not None
    assert [state(p) for p in s] == [state(p) for p in random_one_by_one(300)]


@pytest.mark.parametrize("start, stop", [(0, 7), (113, 114), (250, 300), (40, 40)])
def test_a_piece_of_random_is_the_cut_of_the_whole(start, stop):
    whole = problems.get_set("random", size=300)
    piece = problems.get_slice("random", start, stop, size=300)
    assert len(piece) == stop - start and piece.options == whole.options
    assert [state(p) for p in piece] == [state(p) for p in whole[start:stop]]
    if stop > start:
        np.testing.assert_array_equal(piece.L, whole.L[start:stop])
        np.testing.assert_array_equal(piece.Y, whole.Y[start:stop])


@pytest.mark.parametrize("name", problems.default_sets())
def test_every_default_set_survives_pickle_save_and_load_bit_for_bit(name, tmp_path):
    s = problems.get_set(name)
    loaded = ProblemSet.load(s.save(tmp_path / "s.npz"))
    assert loaded.columns is not None
    again = pickle.loads(pickle.dumps(loaded))
    expected = [state(p) for p in s]
    assert [state(p) for p in loaded] == expected and [state(p) for p in again] == expected
    half = len(s) // 2
    assert [state(p) for p in loaded[half:]] == expected[half:]
    assert [state(p) for p in loaded[[0, len(s) - 1]]] == [expected[0], expected[-1]]


@pytest.mark.parametrize("name", problems.default_sets())
def test_instances_that_share_the_derived_quantities_of_their_set_have_their_own_bits(name, tmp_path):
    s = problems.get_set(name)
    loaded = ProblemSet.load(s.save(tmp_path / "s.npz"))
    sharing = pickle.loads(pickle.dumps(loaded)).share_derived(compute=True)
    for i, (p, q) in enumerate(zip(s, sharing)):
        assert set(CACHED) <= set(vars(q))  # taken from the set, not computed by the instance
        for k in sorted(CACHED):
            a, b = getattr(p, k), vars(q)[k]
            assert a.shape == b.shape and a.tobytes() == b.tobytes(), (i, k)
    fresh = pickle.loads(pickle.dumps(loaded))
    assert not set(CACHED) & set(vars(fresh[0]))  # without share_derived an instance computes its own
    some = pickle.loads(pickle.dumps(loaded)).share_derived()
    some.Y  # noqa: B018 - the set computes Y only: its instances take Y and compute the rest themselves
    assert set(CACHED) & set(vars(some[len(s) - 1])) == {"Y"}
    if len(s) >= 16:  # two positions of many: the five are computed for those two alone, stacked on their rows
        few = pickle.loads(pickle.dumps(loaded))
        few.Y  # noqa: B018 - computed for the set already: taken from it, not computed again
        few.share_derived(compute=True, positions=[-1, 3])  # -1: the last, as s[-1]
        assert set(vars(few)["_derived_some"]) == set(CACHED) - {"Y"}
        for i in (3, len(s) - 1):
            assert set(CACHED) <= set(vars(few[i]))
            for k in sorted(CACHED):
                assert getattr(s[i], k).tobytes() == vars(few[i])[k].tobytes(), (i, k)
        assert set(CACHED) & set(vars(few[4])) == {"Y"}  # not one of the positions: computes the rest itself
        other = pickle.loads(pickle.dumps(loaded)).share_derived(compute=True, positions=[3])
        # the fields in one order, wherever each comes from: the harness compares fingerprints as lists
        assert list(vars(other[3])) == list(vars(few[3]))


def corrupt(columns: dict, k: int, field: str, value) -> tuple[dict, dict]:
    """The columns with row k of ``field`` set to ``value``, and row k's fields as ``LoadProblem`` takes them."""
    out = {key: (np.array(v) if not isinstance(v, dict) else {a: np.array(b) for a, b in v.items()})
           for key, v in columns.items()}
    if field.startswith("arms."):
        out["arms"][field[5:]][k] = value
    elif field.startswith("extra."):
        out["extra"][field[6:]][k] = value
    else:
        out[field][k] = value
    row = {key: v[k] for key, v in out.items() if not isinstance(v, dict)}
    row["extra"] = {a: b[k] for a, b in out.get("extra", {}).items()}
    if "arms" in out:
        row["arms"] = {a: b[k] for a, b in out["arms"].items() if a != "scene"}
    return out, row


def base_columns(n: int = 20, arms: bool = False) -> dict:
    cols = {k: v for k, v in problems.get_set("random", size=n).to_columns().items() if k != "extra"}
    cols = dict(cols)
    cols["extra"] = {"virtual_mass_share": np.full(n, 0.5)}
    if arms:
        rng = np.random.default_rng(0)
        cols["arms"] = {"J1": rng.normal(size=(n, 6, 7)), "J2": rng.normal(size=(n, 6, 6)), "bias1": np.zeros((n, 7)),
                        "bias2": np.zeros((n, 6)), "tau_max1": np.full((n, 7), 50.0), "tau_max2": np.full((n, 6), 50.0)}
    return cols


SHEAR = np.array([[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
BREAKS = [
    ("mass", -1.0), ("mass", np.nan), ("inertia", SHEAR), ("inertia", np.diag([1.0, 1.0, -1.0])),
    ("inertia", np.diag([1.0, 1.0, 3.0])), ("inertia", np.diag([1.0, 1.0, np.inf])), ("r1", [0.0, np.inf, 0.0]),
    ("accel", [np.nan, 0.0, 0.0]), ("lower", np.r_[np.full(11, -1.0), 1e9]), ("lower", np.r_[np.full(11, -1.0), np.inf]),
    ("upper", np.r_[np.full(11, 1.0), -np.inf]), ("upper", np.r_[np.full(11, 1.0), np.nan]),
    ("weights", np.r_[np.ones(11), 0.0]), ("extra.virtual_mass_share", 1.5), ("mass", 1e200),
    ("arms.tau_max1", np.r_[np.ones(6), 0.0]), ("arms.J2", np.full((6, 6), np.nan)),
]


@pytest.mark.parametrize("field, value", BREAKS, ids=[f"{f}-{i}" for i, (f, _) in enumerate(BREAKS)])
def test_from_arrays_gives_the_instance_message_with_its_index(field, value):
    cols, row = corrupt(base_columns(arms=field.startswith("arms.")), 13, field, value)
    if field == "mass" and value == 1e200:
        cols["accel"][13] = row["accel"] = [1e200, 0.0, 0.0]  # Y overflows
    with pytest.raises(ProblemError) as alone:
        LoadProblem(**{**row, "arms": problems.Arms(**row["arms"]) if "arms" in row else None})
    with pytest.raises(ProblemError) as stacked:
        ProblemSet.from_arrays("broken", cols)
    assert str(stacked.value) == f"instance 13: {alone.value}"


def test_the_first_broken_instance_is_named_and_valid_edges_pass():
    cols = base_columns()
    cols["mass"] = np.array(cols["mass"])
    cols["mass"][[4, 9]] = -1.0
    with pytest.raises(ProblemError, match=r"^instance 4: mass: -1.0 breaks the rule"):
        ProblemSet.from_arrays("broken", cols)
    edge = base_columns()
    edge["inertia"] = np.array(edge["inertia"])
    edge["inertia"][2] = np.diag([1.0, 1.0, 2.0])  # the triangle inequality with equality: a thin rod's limit
    edge["extra"] = {"virtual_mass_share": np.r_[0.0, 1.0, np.full(18, 0.5)]}
    s = ProblemSet.from_arrays("edge", edge)
    np.testing.assert_array_equal(s[2].inertia, np.diag([1.0, 1.0, 2.0]))
    with pytest.raises(ProblemError, match=r"r1: rows of shape \(2,\) are wrong; the rule is shape \(3,\)"):
        ProblemSet.from_arrays("bad", {**edge, "r1": np.zeros((20, 2))})
    with pytest.raises(ProblemError, match=r"lower: 19 rows; the rule is one row per instance \(20"):
        ProblemSet.from_arrays("bad", {**edge, "lower": np.full((19, 12), -1.0)})


def test_views_are_shared_light_and_cannot_be_changed():
    s = problems.get_set("random", size=50)
    assert s[3] is s[3] and s[[1, 3]][1] is s[3] and s[2:5][1] is s[3]
    p = s[7]
    for a in (p.inertia, p.r1, p.lower, s.mass, s.upper, s.names):
        assert not a.flags.writeable
        with pytest.raises(ValueError):
            a.setflags(write=True)
    with pytest.raises(AttributeError):
        p.mass = 2.0
    copy = pickle.loads(pickle.dumps(s))
    assert not copy.upper.flags.writeable and copy[7] is not p and state(copy[7]) == state(p)
    with pytest.raises(ValueError):
        copy[7].upper.setflags(write=True)
    with pytest.raises(IndexError):
        s[50]
    assert s[-1].name == "random-00049"


@pytest.mark.parametrize("name", ["random", "lever-arm", "units", "beam"])
def test_a_view_of_a_rigid_set_has_the_general_views_fields_in_its_order(name):
    """``_rigid_view`` (sets without arms and contacts) makes the fields the general view makes, in the same
    order, of the same types and bits (the fingerprints compare them in order)."""
    from ldbench.problems import instance

    pset = problems.get_set(name)
    columns = (pset if pset.columns is not None else ProblemSet.from_arrays(
        pset.name, pset.to_columns(), pset.options, pset.meta)).columns
    assert "arms" not in columns and "contacts" not in columns
    general = {**columns, "contacts": {"contacts_present": np.zeros(len(pset), dtype=bool)}}  # no contact anywhere
    for i in range(0, len(pset), max(1, len(pset) // 25)):
        fast, slow = instance.instance_view(columns, i), instance._instance(general, i)
        assert list(vars(fast)) == list(vars(slow))
        assert [type(v) for v in vars(fast).values()] == [type(v) for v in vars(slow).values()]
        assert fingerprint(fast) == fingerprint(slow)
