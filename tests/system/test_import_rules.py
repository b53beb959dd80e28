"""The import rules of DESIGN.md hold on every source file, and the checker finds each kind of
forbidden import."""

from __future__ import annotations

import pytest
from import_rules import FIRST_PARTY, ROOT, THIRD_PARTY, forbidden_imports, package_dirs, violations


def test_every_source_package_has_rules():
    assert set(package_dirs(ROOT).values()) == set(FIRST_PARTY) == set(THIRD_PARTY)


def test_the_source_tree_keeps_the_import_rules():
    assert violations(ROOT) == []


def test_every_form_of_import_is_read():
    source = (
        "import sli.runtime\n"
        "from sli.runtime.spec import SPEC_V1\n"
        "from sli import runtime\n"
        "from .. import runtime\n"
        "from sli.runtime import loop\n"
        "from onnxruntime import InferenceSession\n"
        "import torch\n"
        "\n"
        "def load():\n"
        "    import sli.runtime.policy\n"
    )
    assert forbidden_imports("models", source) == [
        "1: sli.runtime",
        "2: sli.runtime.spec",
        "3: sli.runtime",
        "4: sli.runtime",  # relative to sli.models
        "5: sli.runtime.loop",  # a module imported by name
        "6: onnxruntime",
        "10: sli.runtime.policy",  # a lazy import inside a function
    ]


@pytest.mark.parametrize(
    ("folder", "source", "reported"),
    [
        ("runtime", "import torch", "1: torch"),
        ("runtime", "from sli.sim.world import World", "1: sli.sim.world"),
        ("drivers", "from sli.runtime.policy import Policy", "1: sli.runtime.policy"),
        ("sim", "from sli.drivers.base import Robot", "1: sli.drivers.base"),
        ("spec", "import numpy as np", "1: numpy"),
        ("spec", "from sli.runtime import policy", "1: sli.runtime.policy"),
        ("options", "from sli.spec import V_MAX", "1: sli.spec"),
        ("export", "from sli.train.sl import calibrate", "1: sli.train.sl"),
        ("train", "from sli.runtime.loop import Loop", "1: sli.runtime.loop"),
        ("train", "import sli.runtime", "1: sli.runtime"),
    ],
)
def test_an_import_outside_the_packages_row_is_reported(folder, source, reported):
    assert forbidden_imports(folder, source) == [reported]


def test_an_optional_extra_is_imported_by_its_own_module_only():
    assert forbidden_imports("train", "import ray", "sli.train.cluster") == []
    assert forbidden_imports("train", "import ray", "sli.train.ppo") == ["1: ray"]


@pytest.mark.parametrize(
    ("folder", "source"),
    [
        ("models", "from sli.spec import SPEC_V1\nimport torch"),
        ("runtime", "import os\nfrom sli.drivers.base import Robot\nimport numpy as np"),
        ("train", "from sli.runtime.observation import ObservationBuilder"),
        ("train", "from sli.runtime import policy"),
        ("drivers", "from sli.sim.world import World\nfrom . import base"),
        ("spec", "import math\nfrom sli.spec.robot import V_MAX"),
        ("drivers", "from sli.options.numbers import real\nfrom sli.spec import WHEELBASE"),
    ],
)
def test_an_allowed_import_passes(folder, source):
    assert forbidden_imports(folder, source) == []


def test_a_model_file_that_imports_the_runtime_fails_the_tree(tmp_path):
    (tmp_path / "pyproject.toml").write_text(
        '[tool.setuptools]\npackage-dir = { "sli.models" = "models", "sli.spec" = "spec" }\n'
    )
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "net.py").write_text("import torch\n\nimport sli.runtime\n")
    (tmp_path / "spec").mkdir()
    (tmp_path / "spec" / "robot.py").write_text("import math\n")
    assert violations(tmp_path) == ["models/net.py:3: sli.runtime"]
    (tmp_path / "models" / "net.py").write_text("import torch\n\nfrom sli.spec import robot\n")
    assert violations(tmp_path) == []
