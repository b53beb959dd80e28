"""The import rules of DESIGN.md ("Layout and imports") as data, and the syntax-tree walk that
checks a source file against them: a package imports only the packages its row of the table
names, and the third-party libraries named there (torch never on the robot's side), plus the
standard library. Used by tests/system/test_import_rules.py and test_packaging.py."""

from __future__ import annotations

import ast
import functools
import sys
import tomllib
from pathlib import Path

from locations import ROOT

# The leaves: they import only the standard library, and every other package may import them.
LEAVES = {"spec", "options"}
# Folder → what else its files may import from `sli`: a package, or one module of one
# ("runtime.x").
FIRST_PARTY: dict[str, set[str]] = {
    "spec": set(),
    "options": set(),
    "runtime": {"drivers"},  # the simulator only through drivers
    "drivers": {"sim", "perception"},  # the laser tracker as a track source
    # sli-track reads scans from bags, logs and recordings with the drivers' readers.
    "perception": {"drivers.importers", "drivers.recording_format", "drivers.recording_reader"},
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
        "perception",
        "drivers.importers",  # sli-train legs reads the annotated bags
        "drivers.laser_pedestrians",  # sli-eval --pedestrians laser
        "runtime.observation",
        "runtime.policy",
        "runtime.interaction",
        "runtime.arbiter",
        "export.onnx_export",  # PPO's rollout graph
    },
}
THIRD_PARTY: dict[str, set[str]] = {
    "spec": set(),
    "options": set(),
    "runtime": {"numpy", "cv2", "onnxruntime", "zenoh", "foxglove"},
    "drivers": {"numpy", "serial", "mcap", "rosbags", "zstandard"},
    "sim": {"numpy", "cv2", "pyrvo"},
    "perception": {"numpy", "scipy", "onnxruntime", "rosbags"},
    "models": {"numpy", "torch"},
    "export": {"numpy", "torch", "onnx", "onnxruntime", "onnxscript"},
    "train": {
        "numpy",
        "cv2",
        "torch",
        "ray",
        "rosbags",
        "onnx",
        "onnxruntime",
        "sklearn",
        "skl2onnx",
    },
}
# Libraries of an optional extra: only these modules may import them.
CONFINED: dict[str, set[str]] = {
    "ray": {"sli.train.cluster"},
    "foxglove": {"sli.runtime.live_view"},
    "sklearn": {"sli.train.legs"},  # the leg classifier's trainer
    "skl2onnx": {"sli.train.legs"},
}


@functools.cache
def package_dirs(root: Path) -> dict[str, str]:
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
    folder = package_dirs(root).get(".".join(parts[:2]))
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
    for package, folder in sorted(package_dirs(root).items()):
        for path in sorted((root / folder).rglob("*.py")):
            # A package's own file keeps `__init__`: a relative import resolves from the package.
            rel = path.relative_to(root / folder).with_suffix("")
            module = ".".join((package, *rel.parts))
            for problem in forbidden_imports(folder, path.read_text(), module, root):
                found.append(f"{path.relative_to(root)}:{problem}")
    return found
