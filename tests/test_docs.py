"""The documentation: the Sphinx site builds in strict mode, and every Python example of the README and of
the pages under docs/ runs as written.

The examples that read a finished run use ``results/example``: the test runs a small real configuration
into that directory first (in a temporary working directory, where the examples also write their files).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def python_blocks(page: Path) -> list[tuple[int, str]]:
    text = page.read_text(encoding="utf-8")
    return [(text[: m.start()].count("\n") + 2, m.group(1)) for m in re.finditer(r"^```python\n(.*?)^```", text, re.M | re.S)]


EXAMPLES = [pytest.param(page, line, code, id=f"{page.relative_to(ROOT)}:{line}")
            for page in PAGES for line, code in python_blocks(page)]


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """A working directory with a finished run at results/example (beam and dual-panda, two methods)."""
    import ldbench
    from ldbench.bench.run import config

    cwd = tmp_path_factory.mktemp("docs-examples")
    cfg = config.from_dict({"sets": ["beam", "dual-panda"], "matrix": [{"methods": ["pinv", "qp-osqp"]}],
                            "timing": {"enabled": False}, "invariance": {"enabled": False}}, "example")
    outcome = ldbench.run(cfg, cwd / "results" / "example", executor="serial", progress=False, note=lambda s: None)
    assert outcome.ok
    return cwd


def test_the_pages_have_examples():
    assert len(EXAMPLES) >= 6


@pytest.mark.parametrize("page, line, code", EXAMPLES)
def test_example_runs_as_written(page, line, code, workdir, monkeypatch):
    monkeypatch.chdir(workdir)
    namespace: dict = {"__name__": "__docs_example__"}
    exec(compile(code, f"{page.name}:{line}", "exec"), namespace)


def test_documentation_site_builds_in_strict_mode(tmp_path):
    built = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                            str(ROOT / "docs"), str(tmp_path / "html")], capture_output=True, text=True,
                           env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert built.returncode == 0, built.stdout + built.stderr
    assert (tmp_path / "html" / "metrics.html").is_file() and (tmp_path / "html" / "api.html").is_file()


def test_readme_plugin_example_passes_the_contract_suite(tmp_path):
    """The README's five-line plugin, saved as a file, passes ``ldbench check-method`` as the README says."""
    code = next(code for line, code in python_blocks(ROOT / "README.md") if "class HalfEach(Method)" in code)
    (tmp_path / "half_each.py").write_text(code.split("\nprint(")[0] + "\n")
    checked = subprocess.run([sys.executable, "-m", "ldbench.bench.cli", "check-method", "half_each.py"],
                             cwd=tmp_path, capture_output=True, text=True)
    assert checked.returncode == 0, checked.stdout + checked.stderr


def test_the_readme_configuration_of_a_large_sweep_loads_and_is_within_its_limits(tmp_path):
    """The README's ``big.toml`` is a valid configuration whose set passes its own raised instance limit
    (the default limit refuses it)."""
    from ldbench.bench.run import config

    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = next(m.group(1) for m in re.finditer(r"^```toml\n(.*?)^```", text, re.M | re.S) if "[limits]" in m.group(1))
    (tmp_path / "big.toml").write_text(block, encoding="utf-8")
    cfg = config.load_config(tmp_path / "big.toml")
    assert [s.name for s in cfg.sets] == ["random"] and cfg.limits.instances == 10_000_000
    assert cfg.chunk_size == 10_000  # the pieces the README's table was measured with
    assert not cfg.timing.enabled and not cfg.invariance.enabled
    default = config.load_config("default")
    with pytest.raises(config.ConfigError, match="limits.instances"):
        config._check_size(cfg.sets[0], default.limits, "sets")
