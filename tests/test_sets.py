"""The shared problem sets: registry, determinism, and what each set claims."""

import json
import subprocess
import sys

import numpy as np
import pytest

from ldbench import problems
from ldbench.problems import ProblemError
from ldbench.problems.sets.lift import quintic


def test_registry_lists_the_sets():
    names = problems.available_sets()
    assert {"beam", "random", "lift"} <= set(names)
    for name in names:
        info = problems.set_info(name)
        assert info.description and "\n" not in info.description


def test_unknown_set_and_option_are_clear_errors():
    with pytest.raises(ProblemError, match="unknown; the known sets are"):
        problems.get_set("nope")
    with pytest.raises(ProblemError, match="unknown option 'sizes'; accepted options: size=2000"):
        problems.get_set("random", sizes=3)
    with pytest.raises(ProblemError, match="option size='many' is rejected"):
        problems.get_set("random", size="many")
    assert len(problems.get_set("random", size="7")) == 7  # strings from the CLI are parsed


def test_beam_is_the_hand_checkable_case():
    s = problems.get_set("beam")
    static = s[0]
    np.testing.assert_array_equal(static.r1, [0.5, 0, 0])
    np.testing.assert_array_equal(static.r2, [-0.5, 0, 0])
    np.testing.assert_allclose(static.Y, [0, 0, 98.1, 0, 0, 0])
    np.testing.assert_allclose(s[1].Y, [0, 0, 98.1, 0, 0, 1.8])
    np.testing.assert_allclose(s[2].Y, [0, 0, 108.1, 0, 0, 0])


def test_random_set_ranges():
    s = problems.get_set("random", size=500)
    assert len(s) == 500
    assert s.mass.min() >= 1 and s.mass.max() <= 20
    moments = np.linalg.eigvalsh(s.inertia)
    # Box with sides in [0.1, 1] m: each principal moment in m/12 * [0.02, 2].
    assert (moments >= s.mass[:, None] / 12 * 0.02 * (1 - 1e-9)).all()
    assert (moments <= s.mass[:, None] / 12 * 2.0 * (1 + 1e-9)).all()
    assert np.isfinite(s.lower).all() and np.isfinite(s.upper).all()
    fam = set(s.families)
    assert fam == {"static", "moving"}
    static = s.families == "static"
    assert (s.accel[static] == 0).all() and (np.abs(s.accel[~static]).sum(axis=1) > 0).all()
    # Grasps on opposite faces: the grasps are at least the smallest side (0.1 m) apart.
    assert (np.linalg.norm(s.r1 - s.r2, axis=1) >= 0.1).all()


def test_lift_trajectory_profile_and_derivatives():
    s = problems.get_set("lift", rate=100.0)
    assert len(s) == 201 and s.is_trajectory
    assert set(s.names) == {"lift-turn"}
    np.testing.assert_allclose(s.t, np.arange(201) / 100.0)
    # Rest at both ends; the lift integrates to 0.3 m and the turn to 30 degrees.
    assert np.abs(s.accel[[0, -1]]).max() < 1e-12 and np.abs(s.omega[[0, -1]]).max() < 1e-12
    tt = np.linspace(0, 2, 20001)
    s_, ds, dds = quintic(tt, 2.0)
    assert s_[-1] == pytest.approx(1.0) and s_[0] == 0.0
    np.testing.assert_allclose(np.gradient(s_, tt)[1:-1], ds[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.gradient(ds, tt)[1:-1], dds[1:-1], atol=1e-6)
    np.testing.assert_allclose(np.trapezoid(s.omega[:, 1], s.t), np.deg2rad(30.0), rtol=1e-3)
    # The grasps turn with the box: at the end the lever arm is tilted by 30 degrees.
    # r1 = -R(theta) (-0.3, 0, 0) with R a rotation about y: 0.3 (cos theta, 0, -sin theta).
    th = np.deg2rad(30.0)
    np.testing.assert_allclose(s[-1].r1, 0.3 * np.array([np.cos(th), 0, -np.sin(th)]), atol=1e-12)
    np.testing.assert_allclose(s[-1].r2, -s[-1].r1, atol=1e-12)
    np.testing.assert_allclose(s[-1].Y[:3], [0, 0, 4.0 * 9.81], atol=1e-12)
    assert len(problems.get_set("lift")) == 2001  # 1 kHz default


def test_bad_lift_rate():
    with pytest.raises(ProblemError, match="rate > 0"):
        problems.get_set("lift", rate=-1.0)


_DIGEST = """
import hashlib, sys
from ldbench import problems
s = problems.get_set(sys.argv[1], **({'size': 300} if sys.argv[1] == 'random' else {}))
h = hashlib.sha256()
for a in (s.mass, s.inertia, s.r1, s.r2, s.accel, s.omega, s.alpha, s.lower, s.upper, s.weights, s.Y):
    h.update(a.tobytes())
print(h.hexdigest())
"""


@pytest.mark.parametrize("name", ["random", "lift"])
def test_same_name_and_options_give_identical_arrays_in_two_processes(name):
    digests = {subprocess.run([sys.executable, "-c", _DIGEST, name], capture_output=True, text=True,
                              check=True).stdout for _ in range(2)}
    assert len(digests) == 1


def test_different_options_give_different_instances():
    a, b = problems.get_set("random", size=20), problems.get_set("random", size=21)
    assert not np.array_equal(a.mass, b.mass[:20])


def test_meta_is_json():
    for name in ("beam", "random", "lift"):
        json.dumps(problems.get_set(name, **({"size": 10} if name == "random" else {})).meta)


@pytest.mark.parametrize("name", problems.available_sets())
def test_count_is_the_size_of_the_built_set(name):
    """``count`` answers without building; it must agree with ``build`` (default options and one other)."""
    assert problems.set_size(name) == len(problems.get_set(name))
    other = {"random": {"size": 7}, "lift": {"rate": 7.0}, "lever-arm": {"per_decade": 3}, "share": {"steps": 3}, "commanded-squeeze": {"steps": 4},
             "m-singular": {"per_decade": 1}, "near-infeasible": {"count": 2}, "units": {"count": 1},
             "dual-panda": {"rate": 5.0}, "dual-panda-heavy": {"rate": 3.0}, "dual-ur5": {"rate": 2.5},
             "arm-singularity": {"size": 3}}.get(name)
    if other:
        assert problems.set_size(name, **other) == len(problems.get_set(name, **other))


def test_get_slice_is_the_cut_of_the_whole_set_and_checks_its_range():
    from ldbench.problems import get_slice

    whole = problems.get_set("beam")
    part = get_slice("beam", 1, 3)
    assert [p.name for p in part] == [p.name for p in whole[1:3]]
    assert all(np.array_equal(a.L, b.L) and np.array_equal(a.Y, b.Y) for a, b in zip(whole[1:3], part))
    with pytest.raises(ProblemError, match=r"slice \(2, 1\) breaks the rule 0 <= start <= stop"):
        get_slice("beam", 2, 1)
