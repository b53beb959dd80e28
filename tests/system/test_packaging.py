"""The robot install is a real wheel, not the editable tree: everything must be inside it."""

from __future__ import annotations

import ast
import importlib.metadata
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

from locations import ROOT


def _package_dirs() -> dict[str, str]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]


def test_every_source_package_is_listed():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
                 ["packages"])  # fmt: skip
    found = set()
    for package, folder in _package_dirs().items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            found.add(".".join((package, *rel)))
    assert found == listed


def test_wheel_holds_every_module_and_the_bundled_model(tmp_path):
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path), str(ROOT)],
        check=True,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("sli_runtime-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for package, folder in _package_dirs().items():
        for source in (ROOT / folder).rglob("*.py"):
            rel = source.relative_to(ROOT / folder)
            assert "/".join((*package.split("."), *rel.parts)) in names, source
    assert "sli/runtime/models/default.onnx" in names


def test_the_robot_install_pulls_neither_torch_nor_ray():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def names(requirements: list[str]) -> set[str]:
        return {re.split(r"[<>=!~\[; ]", r, maxsplit=1)[0].lower() for r in requirements}

    assert not names(project["dependencies"]) & {"torch", "ray"}
    extras = project["optional-dependencies"]
    (ray,) = extras["cluster"]
    assert re.fullmatch(r"ray==[\d.]+", ray)  # pinned: every node of a cluster needs the same
    assert "sli-runtime[cluster]" in extras["dev"]  # the tests run a real Ray cluster


# The folders of the robot install: what `pip install .` (no extras) must be able to run.
ROBOT_FOLDERS = ("runtime", "drivers", "sim")


def _imported_modules(source: Path) -> set[str]:
    """Top-level names of every module `source` imports, inside functions too."""
    names = set()
    for node in ast.walk(ast.parse(source.read_text(), str(source))):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _names(requirements: list[str]) -> set[str]:
    return {_normalized(re.split(r"[<>=!~ ;\[]", req, maxsplit=1)[0]) for req in requirements}


def test_every_third_party_import_of_the_robot_install_is_a_core_dependency():
    """sli-record import-bag on a robot needs rosbags: a module that only an extra provides
    would fail there with a traceback. The one exception is the `live` extra of the live view,
    which `--foxglove` asks for in one line (tests/runtime/test_live_view.py)."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = _names(project["dependencies"])
    live = _names(project["optional-dependencies"]["live"])
    providers = importlib.metadata.packages_distributions()
    for folder in ROBOT_FOLDERS:
        for source in (ROOT / folder).rglob("*.py"):
            allowed = core | live if source.name == "live_view.py" else core
            third_party = _imported_modules(source) - set(sys.stdlib_module_names) - {"sli"}
            for module in sorted(third_party):
                distributions = {_normalized(d) for d in providers.get(module, [module])}
                assert distributions & allowed, f"{source} imports {module}: not a dependency"
