"""The robot install is a real wheel, not the editable tree: everything must be inside it."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
import tomllib
import zipfile

from import_rules import CONFINED, THIRD_PARTY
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
    assert "sli/perception/models/legs.onnx" in names  # the leg classifier of --pedestrians laser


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
ROBOT_FOLDERS = ("runtime", "drivers", "sim", "perception")


def _normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _names(requirements: list[str]) -> set[str]:
    return {_normalized(re.split(r"[<>=!~ ;\[]", req, maxsplit=1)[0]) for req in requirements}


def test_every_library_the_robot_install_may_import_is_a_core_dependency():
    """sli-record import-bag on a robot needs rosbags: a module that only an extra provides
    would fail there with a traceback. The import rules (tests/import_rules.py) bound what the
    code imports; a library confined to one module of an extra (the live view's foxglove-sdk,
    which `--foxglove` asks for in one line) is the exception."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = _names(project["dependencies"])
    providers = importlib.metadata.packages_distributions()
    for folder in ROBOT_FOLDERS:
        for module in sorted(THIRD_PARTY[folder] - set(CONFINED)):
            distributions = {_normalized(d) for d in providers.get(module, [module])}
            assert distributions & core, f"{folder}/ may import {module}: not a core dependency"
