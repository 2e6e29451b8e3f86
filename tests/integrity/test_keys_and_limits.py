"""Configuration keys that identify their values, and limits that refuse clearly instead of running out of
memory after minutes, or cap what a method may take."""

import time

import numpy as np
import pytest

from integrity_helpers import ldbench, ldbench_process, one_line, run, tiny_config

from ldbench import methods
from ldbench.bench import ConfigError
from ldbench.bench.run import config, plan
from ldbench.methods import MethodError

ONES = "(1,1,1,1,1,1,1,1,1,1,1,1)"
TORQUES_LIGHT = "(1,1,1,0.01,0.01,0.01,1,1,1,0.01,0.01,0.01)"


def test_two_weight_vectors_are_two_configurations(adversaries, tmp_path):
    out = run(tiny_config([f"pinv-weighted[weights={ONES},{TORQUES_LIGHT}]"], sets=("beam",)), tmp_path / "r",
              adversaries)
    sol = out.results.solutions
    keys = sorted(sol.method_key.unique())
    assert len(keys) == 2 and len(sol) == 6
    assert "pinv-weighted[weights=(1.0,1.0,1.0,0.01,0.01,0.01,1.0,1.0,1.0,0.01,0.01,0.01)]" in keys
    # and the answers differ: the second weights make wrist torques cheap
    a, b = (sol[sol.method_key == k].sort_values("instance") for k in keys)
    assert not np.allclose(a[[f"f{j}" for j in range(12)]].to_numpy(), b[[f"f{j}" for j in range(12)]].to_numpy())


def test_a_grid_over_eps_keeps_every_configuration():
    grid = methods.expand("s-inverse[eps=(0,0,0,0,0,0),(1,0,0,0,0,0),(0,1,0,0,0,0)]")
    assert len({m.key for m in grid}) == 3
    same = methods.expand("s-inverse[eps=(1,0,0,0,0,0),(1,0,0,0,0,0)]")
    assert same[0].key == same[1].key  # the same value, the same key


def test_callables_with_different_content_get_different_keys():
    def constant(value):
        return lambda p: np.full(6, value)

    a, b = methods.get("s-inverse", eps=constant(0.0)), methods.get("s-inverse", eps=constant(1.0))
    assert a.key != b.key and "constant.<locals>.<lambda>#" in a.key
    assert methods.get("s-inverse", eps=constant(1.0)).key == b.key


def test_a_long_array_is_keyed_by_a_digest_of_its_content():
    from ldbench.methods.base import _param_repr

    a, b = np.zeros((6, 12)), np.zeros((6, 12))
    b[2, 3] = 1e-300
    assert _param_repr(a, identify=True) != _param_repr(b, identify=True)
    assert _param_repr(a, identify=True) == _param_repr(a.copy(), identify=True)
    assert _param_repr(a, identify=True).startswith("array(6,12)#")


def test_configurations_sharing_a_key_but_not_their_values_are_refused(monkeypatch):
    monkeypatch.setattr(methods.base, "_param_repr", lambda value, identify=False: "same")
    cfg = config.from_dict({"sets": ["beam"], "matrix": [{"methods": [f"pinv-weighted[weights={ONES},{TORQUES_LIGHT}]"]}]},
                           "t")
    with pytest.raises(MethodError, match="share the key"):
        plan.make_plan(cfg, with_reference=False)


def test_a_huge_grid_is_refused_before_anything_is_built(tmp_path):
    spec = "s-inverse[c1=" + ",".join(str(k / 1000) for k in range(1000)) + ",M=proposed,example1]"
    assert methods.registry.configuration_count(spec) == 2000
    t0 = time.perf_counter()
    with pytest.raises(MethodError, match="expands to 2000 configurations .*the limit is 1000"):
        methods.expand(spec)
    assert time.perf_counter() - t0 < 1
    cfg = config.from_dict({"sets": ["beam"], "matrix": [{"methods": [spec]}]}, "t")
    with pytest.raises(MethodError, match="limits.configurations"):
        plan.make_plan(cfg, with_reference=False)
    big = config.from_dict({"sets": ["beam"], "limits": {"configurations": 2000}, "matrix": [{"methods": [spec]}]}, "t")
    assert len(plan.make_plan(big, with_reference=False).methods) == 2000
    million = "s-inverse[c1=" + ",".join(["0.5"] * 1000) + ",M=" + ",".join(["proposed"] * 1000) + "]"
    t0 = time.perf_counter()
    one_line(ldbench("run", "--sets", "beam", "--methods", million, "--out", str(tmp_path / "r")), 2,
             "expands to 1000000 configurations")
    assert time.perf_counter() - t0 < 5 and not (tmp_path / "r").exists()  # and it leaves no directory behind


def test_a_huge_set_is_refused_before_it_is_built(tmp_path):
    r = ldbench_process("run", "--sets", "random[size=1000000000]", "--out", tmp_path / "r", timeout=60)
    one_line(r, 2, "random", "1000000000 instances", "the limit is 100000", "limits.instances")
    toml = tmp_path / "c.toml"
    toml.write_text('sets = ["lift"]\n[options.lift]\nrate = 1e12\n[[matrix]]\nmethods = ["pinv"]\n')
    one_line(ldbench("run", "--config", str(toml), "--out", str(tmp_path / "r")), 2, "lift", "limits.instances")
    toml.write_text('sets = ["random"]\n[options.random]\nsize = 200000\n[limits]\ninstances = 300000\n'
                    '[[matrix]]\nmethods = ["pinv"]\n')
    assert config.load_config(toml).sets[0].options == {"size": 200000}  # under a raised limit: accepted
    assert not (tmp_path / "r").exists()


def test_too_many_rounds_are_refused():
    with pytest.raises(ConfigError, match=r"timing.rounds = 1000000000000 breaks the rule: at most limits.rounds = 1000"):
        config.from_dict({"timing": {"rounds": 10**12}, "matrix": [{"methods": ["pinv"]}]}, "t")
    assert config.from_dict({"timing": {"rounds": 2000}, "limits": {"rounds": 5000},
                             "matrix": [{"methods": ["pinv"]}]}, "t").timing.rounds == 2000


@pytest.mark.parametrize("key, value", [("configurations", 0), ("instances", -1), ("rounds", 1.5),
                                        ("consecutive_timeouts", -1), ("memory_mb", "lots"), ("unknown", 1)])
def test_bad_limits_are_one_clear_error(key, value):
    with pytest.raises(ConfigError, match=f"limits.{key}"):
        config.from_dict({"limits": {key: value}, "matrix": [{"methods": ["pinv"]}]}, "t")


def test_a_method_that_exhausts_its_memory_cap_gets_error_rows(adversaries, tmp_path):
    cfg = tiny_config(["a-leak", "a-honest"], sets=("random",), chunk_size=12, limits={"memory_mb": 200})
    out = run(cfg, tmp_path / "r", adversaries, executor="process", jobs=1)
    sol = out.results.solutions
    leak = sol[sol.method_key == "a-leak"].sort_values("instance")
    assert (leak.status.iloc[:3] == "solved").all()  # 3 x 40 MB fit in 200 MB, 12 x 40 MB do not
    errors = leak[leak.status == "error"]
    assert len(errors) >= 6 and errors.message.str.contains("MemoryError").all()
    assert (sol[sol.method_key == "a-honest"].status == "solved").all()  # the worker started afresh for it
    assert out.complete
