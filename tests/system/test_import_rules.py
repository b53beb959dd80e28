"""The import rules of DESIGN.md ("Layout and imports"), checked on the syntax tree of every
source file: a package imports only the packages its row of the table names, and the third-party
libraries named there (torch never on the robot's side), plus the standard library."""

from __future__ import annotations

import ast
import functools
import sys
import tomllib
from pathlib import Path

import pytest
from locations import ROOT

# The leaves: they import only the standard library, and every other package may import them.
LEAVES = {"spec", "options"}
# Folder → what else its files may import from `sli`: a package, or one module of one
# ("runtime.x").
FIRST_PARTY: dict[str, set[str]] = {
    "spec": set(),
    "options": set(),
    "runtime": {"drivers"},  # the simulator only through drivers
    "drivers": {"sim"},
    "sim": set(),
    "models": set(),
    # Calibration replays recordings and simulated episodes; the int8 gate drives sli-eval's
    # episodes with both models.
    "export": {
        "models",
        "runtime.observation",
        "runtime.policy",
        "drivers.base",
        "drivers.replay_robot",
        "sim",
        "train.evaluate",
        "train.model_planner",
        "train.processes",
    },
    # sli-eval and PPO run what the robot runs: its observation, ONNX runner and beep decision.
    "train": {
        "models",
        "sim",
        "runtime.observation",
        "runtime.policy",
        "runtime.interaction",
        "runtime.arbiter",
    },
}
THIRD_PARTY: dict[str, set[str]] = {
    "spec": set(),
    "options": set(),
    "runtime": {"numpy", "cv2", "onnxruntime", "zenoh"},
    "drivers": {"numpy", "serial", "mcap", "rosbags", "zstandard"},
    "sim": {"numpy", "cv2", "pyrvo"},
    "models": {"numpy", "torch"},
    "export": {"numpy", "torch", "onnx", "onnxruntime", "onnxscript"},
    "train": {"numpy", "cv2", "torch", "ray"},
}
# Libraries of an optional extra: only these modules may import them.
CONFINED: dict[str, set[str]] = {"ray": {"sli.train.cluster"}}


@functools.cache
def _package_dirs(root: Path) -> dict[str, str]:
    """Package → folder (`sli.runtime` → `runtime`), as pyproject.toml installs them."""
    return tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]


def _imported(source: str, module: str, root: Path) -> list[tuple[int, str]]:
    """(line, dotted name) of every import in `source`, the file of `module`, wherever it stands
    in the file (a function's lazy import counts too)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolved against the importing module's package
                parts = module.split(".")[: -node.level]
                base = ".".join([*parts, base] if base else parts)
            for alias in node.names:
                # `from sli.runtime import policy` imports the module sli.runtime.policy.
                sub = f"{base}.{alias.name}"
                found.append((node.lineno, sub if _is_sli_module(sub, root) else base))
    return found


def _is_sli_module(dotted: str, root: Path) -> bool:
    parts = dotted.split(".")
    if parts[0] != "sli" or len(parts) < 2:
        return False
    folder = _package_dirs(root).get(".".join(parts[:2]))
    if folder is None:
        return False
    path = root / folder / Path(*parts[2:]) if len(parts) > 2 else root / folder
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def forbidden_imports(
    folder: str, source: str, module: str | None = None, root: Path = ROOT
) -> list[str]:
    """What `source`, a file of the package in `folder`, imports against the rules: one
    `line: name` entry per forbidden import, empty when it keeps them."""
    allowed_sli = {folder, *FIRST_PARTY[folder]} | (set() if folder in LEAVES else LEAVES)
    problems = []
    module = module or f"sli.{folder}.module"
    for line, name in _imported(source, module, root):
        top, *rest = name.split(".")
        if top == "sli":
            inner = ".".join(rest)
            ok = any(inner == a or inner.startswith(a + ".") for a in allowed_sli)
        else:
            ok = top in sys.stdlib_module_names or top in THIRD_PARTY[folder]
            ok = ok and module in CONFINED.get(top, {module})
        if not ok:
            problems.append(f"{line}: {name}")
    return problems


def violations(root: Path) -> list[str]:
    """Every forbidden import in the source packages below `root`, as `path:line: name`."""
    found = []
    for package, folder in sorted(_package_dirs(root).items()):
        for path in sorted((root / folder).rglob("*.py")):
            # A package's own file keeps `__init__`: a relative import resolves from the package.
            rel = path.relative_to(root / folder).with_suffix("")
            module = ".".join((package, *rel.parts))
            for problem in forbidden_imports(folder, path.read_text(), module, root):
                found.append(f"{path.relative_to(root)}:{problem}")
    return found


def test_every_source_package_has_rules():
    assert set(_package_dirs(ROOT).values()) == set(FIRST_PARTY) == set(THIRD_PARTY)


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
