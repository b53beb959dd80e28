"""The robot install is a real wheel, not the editable tree: everything must be inside it."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
import zipfile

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
