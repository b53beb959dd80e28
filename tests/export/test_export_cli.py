"""`sli-train init` and `sli-export` as a user runs them, and every checkpoint that sli-export
must refuse: exit code 2, one line on stderr, no traceback, no output file."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import torch

from sli.models import FORMAT_VERSION, build_networks, checkpoint_payload, make_provenance

BIN = Path(sys.executable).parent


def run(tool: str, *args: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(BIN / tool), *map(str, args)], capture_output=True, text=True, timeout=120
    )


def assert_refused(done: subprocess.CompletedProcess[str], directory: Path, keep: set[str]):
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sli-export: error: "), done.stderr
    assert {p.name for p in directory.iterdir()} == keep  # no output, no temporaries


def test_init_then_export_through_the_console_scripts(tmp_path):
    ckpt, model = tmp_path / "c.pt", tmp_path / "policy.onnx"
    done = run("sli-train", "init", "--arch", "compact", "--seed", 3, "-o", ckpt)
    assert done.returncode == 0, done.stderr
    done = run("sli-export", ckpt, "-o", model)
    assert done.returncode == 0, done.stderr
    assert model.stat().st_size > 100_000
    assert "arch compact, seed 3" in done.stdout
    assert "ok   onnxruntime vs torch on 256 inputs" in done.stdout
    assert "ok   reference vs torch" in done.stdout
    assert f"wrote {model}" in done.stdout.splitlines()[-1]
    assert "Traceback" not in done.stderr


def _base() -> dict:
    return checkpoint_payload(*build_networks("compact", seed=0), make_provenance("pytest", 0))


def mutated(mutate: Callable[[dict], None]) -> Callable[[Path], None]:
    """A writer of a valid compact checkpoint payload changed by `mutate`."""

    def write(path: Path) -> None:
        payload = _base()
        mutate(payload)
        torch.save(payload, path)

    return write


class _Exploit:
    def __reduce__(self):
        return (print, ("this must never run",))


# Files that are not usable checkpoints at all; test_export_cli_content.py has the checkpoints
# whose content is wrong (split so that each file's subprocesses stay quick).
CASES: dict[str, tuple[Callable[[Path], None] | None, str]] = {
    "missing file": (None, "no such file"),
    "not a checkpoint": (lambda p: p.write_bytes(b"\x00garbage" * 64), "not a checkpoint"),
    "malicious pickle": (lambda p: torch.save({"x": _Exploit()}, p), "could run code"),
    "wrong format tag": (mutated(lambda d: d.update(format="other")), "wrong format tag"),
    "newer version": (
        mutated(lambda d: d.update(version=FORMAT_VERSION + 1)),
        "newer than this code reads",
    ),
}


def check_refusal(tmp_path: Path, write: Callable[[Path], None] | None, message: str) -> None:
    ckpt = tmp_path / "bad.pt"
    if write is not None:
        write(ckpt)
    keep = {p.name for p in tmp_path.iterdir()}
    done = run("sli-export", ckpt, "-o", tmp_path / "out.onnx")
    assert_refused(done, tmp_path, keep)
    assert message in done.stderr
    assert "this must never run" not in done.stdout + done.stderr


@pytest.mark.parametrize("case", CASES)
def test_bad_checkpoint_files_are_refused(tmp_path, case):
    check_refusal(tmp_path, *CASES[case])
