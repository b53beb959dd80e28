"""sli-export refuses bad calibration files and bad arguments like bad checkpoints: exit code 2,
one line on stderr, no traceback, no output file."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from test_export_cli import assert_refused, run

from sli.export import CalibrationError, load_calibration, save_calibration
from sli.export.probes import random_probes
from sli.models import build_networks, make_provenance, save_checkpoint
from sli.spec import SPEC_V1


def _npz(**changes: object) -> Callable[[Path], None]:
    """Writes a 4-observation calibration file with some arrays replaced (None drops one)."""

    def write(path: Path) -> None:
        arrays = {**random_probes(4, seed=2), **changes}
        np.savez(path, **{k: v for k, v in arrays.items() if v is not None})

    return write


def _with_nan(path: Path) -> None:
    batch = random_probes(4, seed=2)
    batch["goal"][2, 1] = np.nan
    save_calibration(path, batch)


# Each of these runs sli-export in a subprocess; the finer validation rules are checked
# in-process below (same code path, no interpreter start per case).
CALIBRATION_CASES: dict[str, tuple[str, Callable[[Path], None] | None, str]] = {
    "missing": ("c.npz", None, "no such file"),
    "not npz": ("c.npz", lambda p: p.write_text("sensor_map,ped_map,goal\n"), "not an .npz"),
    "missing array": ("c.npz", _npz(ped_map=None), "lacks arrays ped_map"),
    "wrong shape": (
        "c.npz",
        _npz(sensor_map=np.ones((4, 1, 32, 32), np.float32)),
        "sensor_map has shape",
    ),
    "NaN": ("c.npz", _with_nan, "goal holds NaN/Inf"),
    "pickled objects": (
        "c.npz",
        _npz(goal=np.array([{"x": 1}] * 4, dtype=object)),
        "pickled objects",
    ),
    "missing recording": ("r.mcap", None, "no such file"),
    "not a recording": ("r.mcap", lambda p: p.write_text("no mcap here\n"), "not an MCAP"),
}


@pytest.mark.parametrize(
    ("write", "message"),
    [
        (lambda p: np.save(p.open("wb"), np.zeros(3)), "single array"),
        (_npz(goal=np.zeros((3, 5), np.float32)), "goal has shape [3, 5], need [4, 5]"),
        (_npz(goal=np.zeros((4, 5), np.int32)), "need floating point"),
        (_npz(sensor_map=np.full((4, 1, 48, 48), 2.0, np.float32)), "outside [0, 1]"),
        (_npz(ped_map=np.full((4, 3, 48, 48), -1.0, np.float32)), "ped_map occupancy"),
        (lambda p: p.mkdir(), "cannot read"),
    ],
)
def test_calibration_validation_rules(tmp_path, write, message):
    path = tmp_path / "calib.npz"
    write(path)
    with pytest.raises(CalibrationError) as error:
        load_calibration(path, SPEC_V1)
    assert message in str(error.value)


def test_calibration_round_trip_and_hash(tmp_path):
    batch = random_probes(3, seed=4)
    batch["goal"] = batch["goal"].astype(np.float64)  # any float dtype is accepted
    save_calibration(tmp_path / "c.npz", batch)
    loaded = load_calibration(tmp_path / "c.npz", SPEC_V1)
    assert loaded.count == 3
    assert loaded.sha256 == hashlib.sha256((tmp_path / "c.npz").read_bytes()).hexdigest()
    for name, array in loaded.observations.items():
        assert array.dtype == np.float32
        np.testing.assert_array_equal(array, batch[name].astype(np.float32))


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ckpt") / "c.pt"
    save_checkpoint(path, *build_networks("compact", seed=0), make_provenance("pytest", 0))
    return path


@pytest.mark.parametrize("case", CALIBRATION_CASES)
def test_bad_calibration_files_are_refused(tmp_path, checkpoint, case):
    name, write, message = CALIBRATION_CASES[case]
    calib = tmp_path / name
    if write is not None:
        write(calib)
    keep = {p.name for p in tmp_path.iterdir()}
    done = run(
        "sli-export", checkpoint, "-o", tmp_path / "q.onnx",
        "--int8", "--calibration", calib, "--calibration-episodes", 0,
    )  # fmt: skip
    assert_refused(done, tmp_path, keep)
    assert message in done.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--calibration", "c.npz"], "--calibration needs --int8"),
        (["--int8", "--calibration-episodes", "0"], "no calibration data"),
        (["--int8", "--gate-episodes", "0"], "--gate-episodes: expected an integer in [1, "),
        (["--int8", "--gate-workers", "nan"], "--gate-workers: expected an integer"),
        (["-o", "missing-dir/model.onnx"], "does not exist"),
    ],
)
def test_bad_arguments_are_refused(tmp_path, checkpoint, args, message):
    done = run("sli-export", checkpoint, *[str(tmp_path / a) if "/" in a else a for a in args])
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert message in done.stderr
    assert list(tmp_path.iterdir()) == []


def test_refuses_to_overwrite_its_own_checkpoint(tmp_path, checkpoint):
    ckpt = tmp_path / "c.pt"
    ckpt.write_bytes(checkpoint.read_bytes())
    done = run("sli-export", ckpt, "-o", ckpt)
    assert_refused(done, tmp_path, {"c.pt"})
    assert "would overwrite its source" in done.stderr
    assert ckpt.read_bytes() == checkpoint.read_bytes()
