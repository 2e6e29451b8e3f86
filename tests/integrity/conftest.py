"""The adversarial plugin (``integrity_helpers.ADVERSARIES``) as a fixture of each module, unloaded after it:
other test modules run every available method, and these must not be among them."""

import pytest

from integrity_helpers import ADVERSARIES

from ldbench import methods


@pytest.fixture(scope="module")
def adversaries(tmp_path_factory):
    path = tmp_path_factory.mktemp("plugin") / "adversaries.py"
    path.write_text(ADVERSARIES)
    yield str(path)
    methods.registry.unload_plugin(path)  # the test methods must not leak into other test modules
