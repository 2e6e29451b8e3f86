"""The ``random`` set built over whole columns: bit for bit the per-instance rule it replaced, pieces that
are cuts of the whole wherever they start (with or without a state from ``stream_states``), and draws that
consume the generator exactly as numpy's own calls do (both ways of making them)."""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ldbench import problems
from ldbench.problems import ProblemError, ProblemSet
from ldbench.problems.sets import box_inertia, rng_for
from ldbench.problems.sets import random as random_module

# numpy's ziggurat for the normal distribution switches to its tail algorithm beyond this (ziggurat_nor_r)
ZIGGURAT_TAIL = 3.6541528853610088


def per_instance_draws(rng):
    """One instance's draws as the set's rule makes them, with numpy's own calls in the rule's order."""
    mass = rng.uniform(1.0, 20.0)
    dims = rng.uniform(0.1, 1.0, 3)
    R = random_module.random_rotation(rng)
    axis = int(rng.integers(3))
    offsets = rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.3, 0.3, 2)
    moving = rng.uniform() >= random_module.STATIC_FRACTION
    motion = (rng.normal(0.0, 1.5, 3), rng.normal(0.0, 1.0, 3), rng.normal(0.0, 2.0, 3)) if moving else None
    u = rng.uniform(0.4, 1.4, 2)
    v = rng.uniform(0.05, 0.8, 2)
    return mass, dims, R, axis, offsets, motion, u, v


def per_instance_build(start: int, stop: int, size: int) -> ProblemSet:
    """The set as the per-instance rule builds it: the draws of every instance before ``start`` replayed,
    then one instance at a time (the construction this module had before it was built over columns)."""
    rng = rng_for("random", {"size": size})
    for _ in range(start):
        per_instance_draws(rng)
    n, G = stop - start, random_module.G
    cols = {"mass": np.empty(n), "inertia": np.empty((n, 3, 3)), "r1": np.empty((n, 3)), "r2": np.empty((n, 3)),
            "accel": np.zeros((n, 3)), "omega": np.zeros((n, 3)), "alpha": np.zeros((n, 3)), "upper": np.empty((n, 12))}
    moving_rows = np.zeros(n, dtype=bool)
    for j in range(n):
        mass, dims, R, axis, offsets, motion, u, v = per_instance_draws(rng)
        others = [i for i in range(3) if i != axis]
        grasps = []
        for side, offset in zip((-1.0, 1.0), offsets):
            p = np.zeros(3)
            p[axis] = side * dims[axis] / 2
            p[others] = offset * dims[others]
            grasps.append(R @ p)
        if motion is not None:
            moving_rows[j] = True
            cols["accel"][j], cols["omega"][j], cols["alpha"][j] = motion
        r1, r2 = -grasps[0], -grasps[1]
        bound = cols["upper"][j]
        bound[0:3], bound[3:6] = u[0] * mass * G, v[0] * mass * G * np.sqrt(r1.dot(r1))
        bound[6:9], bound[9:12] = u[1] * mass * G, v[1] * mass * G * np.sqrt(r2.dot(r2))
        cols["mass"][j] = mass
        cols["inertia"][j] = R @ box_inertia(mass, dims) @ R.T
        cols["r1"][j], cols["r2"][j] = r1, r2
    cols["lower"] = -cols["upper"]
    cols["set"] = np.full(n, "random")
    cols["name"] = np.array([f"random-{k:05d}" for k in range(start, stop)], dtype=str)
    cols["family"] = np.where(moving_rows, "moving", "static")
    return ProblemSet.from_arrays("random", cols)


def assert_same_columns(a, b, where=""):
    """Every column of two sets (or two mappings of columns) equal bit for bit, with the same dtype and shape."""
    a, b = ((x.columns if x.columns is not None else x.to_columns()) if isinstance(x, ProblemSet) else x for x in (a, b))
    assert set(a) == set(b), where
    for key in a:
        if hasattr(a[key], "keys"):
            assert_same_columns(a[key], b[key], f"{where}.{key}")
            continue
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert (x.dtype, x.shape) == (y.dtype, y.shape), f"{where}.{key}: {x.dtype}{x.shape} != {y.dtype}{y.shape}"
        assert x.tobytes() == y.tobytes(), f"{where}.{key}: {int(np.sum(x != y))} values differ"


@pytest.mark.parametrize("size", [1, 7, 523, 2000])
def test_the_set_is_the_per_instance_rule_bit_for_bit(size):
    s = problems.get_set("random", size=size)
    assert_same_columns(s, per_instance_build(0, size, size))
    assert s.meta["construction"] == {"static_fraction": 0.3, "force_factor": [0.4, 1.4], "torque_factor": [0.05, 0.8],
                                      "force_bound": "|F_ij| <= u_i m g", "torque_bound": "|n_ij| <= v_i m g |r_i|"}
    assert isinstance(s.meta["fractions"], dict) == (size == 2000)  # measured on the default set only


@pytest.mark.parametrize("kernel", [False, True])
def test_the_set_is_the_per_instance_rule_with_either_way_of_drawing(kernel, monkeypatch):
    monkeypatch.setattr(random_module, "KERNEL", kernel)
    monkeypatch.setattr(random_module, "_CHECKPOINTS", {})
    assert_same_columns(problems.get_set("random", size=311), per_instance_build(0, 311, 311))
    assert_same_columns(problems.get_slice("random", 200, 250, size=311), per_instance_build(200, 250, 311))


def test_a_piece_past_one_hundred_thousand_is_the_per_instance_rule():
    """Names of six digits and a piece in the middle of a large set; the walk to its start uses the kernel."""
    start, stop, size = 99_995, 100_003, 100_010
    assert_same_columns(problems.get_slice("random", start, stop, size=size), per_instance_build(start, stop, size))


@settings(max_examples=20, deadline=None)
@given(st.integers(1, 700).flatmap(lambda size: st.tuples(
    st.just(size), st.integers(0, size).flatmap(lambda a: st.tuples(st.just(a), st.integers(a, size))))))
def test_every_piece_is_the_cut_of_the_whole_with_and_without_a_state(case):
    size, (start, stop) = case
    whole = problems.get_set("random", size=size)
    cut = whole[start:stop]
    assert_same_columns(problems.get_slice("random", start, stop, size=size), cut)
    (recipe,) = problems.slice_recipes("random", [(start, stop)], size=size)
    assert recipe.state["start"] == start and len(recipe) == stop - start
    piece = pickle.loads(pickle.dumps(recipe)).build()
    assert_same_columns(piece, cut)
    assert piece.options == whole.options == {"size": size}


def test_stream_states_walk_once_for_any_order_of_starts_and_match_numpy_calls():
    size = 400
    starts = [300, 0, 150, 300, 400]
    states = random_module.stream_states(starts, size=size)
    assert [s["start"] for s in states] == starts
    rng = rng_for("random", {"size": size})
    for k in range(size + 1):
        if k in starts:
            assert states[starts.index(k)]["bit_generator"] == rng.bit_generator.state, k
        if k < size:
            per_instance_draws(rng)
    assert len(pickle.dumps(states[2])) < 400  # small enough to travel in every piece's recipe


@pytest.mark.parametrize("kernel", [False, True])
def test_both_ways_of_drawing_consume_the_stream_as_numpy_calls_do(kernel):
    """Draws of 6000 instances (ziggurat tails and wedges included) and a bounded integer that rejects its
    first 32-bit half: the same numbers as numpy's calls, and the generator left in the same state."""
    n = 6000
    rng, oracle = rng_for("random", {"size": n}), rng_for("random", {"size": n})
    doubles, quaternion, axis, normals = random_module._consume(rng, n, keep=True, kernel=kernel)
    draws = [per_instance_draws(oracle) for _ in range(n)]
    assert rng.bit_generator.state == oracle.bit_generator.state
    columns = random_module._uniform_columns(doubles)
    np.testing.assert_array_equal(columns["mass"][:, 0], [d[0] for d in draws])
    np.testing.assert_array_equal(columns["dims"], [d[1] for d in draws])
    assert np.array_equal(random_module._rotations(quaternion), np.array([d[2] for d in draws]))
    np.testing.assert_array_equal(axis, [d[3] for d in draws])
    np.testing.assert_array_equal(columns["offsets"], [np.concatenate(d[4]) for d in draws])
    moving = np.array([d[5] is not None for d in draws])
    np.testing.assert_array_equal(columns["moving"][:, 0] >= random_module.STATIC_FRACTION, moving)
    motion = np.array([np.concatenate(d[5]) for d in draws if d[5] is not None])
    np.testing.assert_array_equal(0.0 + np.repeat([1.5, 1.0, 2.0], 3) * normals[moving], motion)
    assert not normals[~moving].any()
    np.testing.assert_array_equal(columns["u"], [d[6] for d in draws])
    np.testing.assert_array_equal(columns["v"], [d[7] for d in draws])
    assert (np.abs(normals) > ZIGGURAT_TAIL).any() or (np.abs(quaternion) > ZIGGURAT_TAIL).any()

    # the next integer draw takes the buffered 32-bit half 0, which Lemire's method rejects (0 * 3 mod 2^32 < 1)
    state = dict(rng.bit_generator.state, has_uint32=1, uinteger=0)
    rng.bit_generator.state, oracle.bit_generator.state = state, state
    doubles, quaternion, axis, normals = random_module._consume(rng, 3, keep=True, kernel=kernel)
    draws = [per_instance_draws(oracle) for _ in range(3)]
    assert rng.bit_generator.state == oracle.bit_generator.state
    np.testing.assert_array_equal(axis, [d[3] for d in draws])
    np.testing.assert_array_equal(random_module._uniform_columns(doubles)["u"], [d[6] for d in draws])


def test_names_as_code_points_are_the_formatted_names_at_the_width_of_the_whole_set():
    for start, stop, size in [(0, 1, 1), (0, 12, 12), (99_990, 100_000, 100_000), (99_990, 100_010, 100_010),
                              (999_998, 1_000_001, 1_000_001), (10**7 - 1, 10**7 + 1, 10**7 + 1)]:
        expected = np.array([f"random-{k:05d}" for k in range(start, stop)], dtype=str)
        got = random_module._names(start, stop, size)
        assert (got.dtype, got.shape, got.tobytes()) == (expected.dtype, expected.shape, expected.tobytes())
    # a piece of a larger set keeps the whole set's width: shorter names end in code point 0
    assert random_module._names(5, 7, 200_000).dtype == np.dtype("<U13")
    assert random_module._names(5, 5, 200_000).dtype == np.dtype("<U13")


def test_states_and_recipes_refuse_what_does_not_belong_to_them():
    with pytest.raises(ProblemError, match=r"start 401 breaks the rule 0 <= start <= 400"):
        random_module.stream_states([0, 401], size=400)
    (state,) = random_module.stream_states([100], size=400)
    with pytest.raises(ProblemError, match=r"start=100\) is given for \(size=400, start=101\)"):
        random_module.build_slice(101, 110, 400, state=state)
    with pytest.raises(ProblemError, match=r"size=400, start=100\) is given for \(size=500, start=100\)"):
        random_module.build_slice(100, 110, 500, state=state)
    with pytest.raises(ProblemError, match="is not a state of the set's generator"):
        random_module.build_slice(100, 110, 400, state=dict(state, bit_generator={"bit_generator": "MT19937"}))
    with pytest.raises(ProblemError, match="a state from stream_states"):
        random_module.build_slice(100, 110, 400, state={"start": 100})
    with pytest.raises(ProblemError, match=r"slice \(5, 3\) breaks the rule 0 <= start <= stop <= 400"):
        problems.slice_recipes("random", [(0, 2), (5, 3)], size=400)
    with pytest.raises(ProblemError, match="unknown option 'sizes'"):
        problems.slice_recipes("random", [(0, 2)], sizes=400)


def test_a_set_without_stream_states_gets_recipes_that_cut_the_whole():
    recipes = problems.slice_recipes("beam", [(0, 2), (1, 3)])
    assert [r.state for r in recipes] == [None, None]
    whole = problems.get_set("beam")
    for r in recipes:
        assert_same_columns(pickle.loads(pickle.dumps(r)).build(), whole[r.start:r.stop])


def test_pieces_without_a_state_start_from_the_states_this_process_passed(monkeypatch):
    """Pieces in any order are cuts of the whole; one that starts where another ended draws nothing more."""
    size = 900
    whole = problems.get_set("random", size=size)
    monkeypatch.setattr(random_module, "_CHECKPOINTS", {})
    dropped = []
    consume = random_module._consume

    def counting(rng, n, keep, kernel=None):
        if not keep:
            dropped.append(n)
        return consume(rng, n, keep, kernel)

    monkeypatch.setattr(random_module, "_consume", counting)
    for start, stop in [(600, 700), (100, 200), (200, 350), (650, 660), (700, 900), (0, 30), (350, 351)]:
        assert_same_columns(problems.get_slice("random", start, stop, size=size), whole[start:stop])
    # walks: to 600 from the seed, to 100 from the seed, none to 200 (a piece ended there), 50 from 600 to 650,
    # none to 700, 0 and 350
    assert dropped == [600, 100, 50]
    (state,) = random_module.stream_states([800], size=size)  # from the state at 700
    assert dropped == [600, 100, 50, 100] and state == random_module.stream_states([800], size=size)[0]
