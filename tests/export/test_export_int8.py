"""Static int8 (QDQ) export from a calibration file: the agreement report, the 99% bar and
--force, and the int8 model's metadata."""

from __future__ import annotations

import hashlib

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from sli.export import export_checkpoint, save_calibration
from sli.export.cli import main as export_main
from sli.export.probes import concat, random_probes, structured_probes, verification_probes
from sli.models import build_networks, make_provenance, save_checkpoint
from sli.runtime.spec import INPUT_NAMES


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    path = tmp_path_factory.mktemp("calib") / "observations.npz"
    save_calibration(path, concat(structured_probes(), random_probes(13, seed=21)))
    return path


def checkpoint_with_beep_margin(path, calibration_path, centre: bool):
    """A compact checkpoint whose beep decisions either sit on the 0.5 threshold (centre=True:
    half the inputs within a hair of it, so int8 rounding flips many) or clear of it."""
    planner, interaction = build_networks("compact", seed=9)
    with np.load(calibration_path) as archive:
        evaluated = concat({k: archive[k] for k in INPUT_NAMES}, verification_probes())
    sensor, peds, goal = (torch.from_numpy(evaluated[k]) for k in INPUT_NAMES)
    with torch.no_grad():
        logits = interaction(peds, planner.action_mean(sensor, peds, goal))
        gap = logits[:, 1] - logits[:, 0]  # > 0 means beep
        interaction.out.bias[1] -= gap.median() if centre else gap.max() + 2.0
    save_checkpoint(path, planner, interaction, make_provenance("pytest", 9))
    return path


def test_int8_model_is_written_with_its_report_and_metadata(tmp_path, calibration):
    ckpt = checkpoint_with_beep_margin(tmp_path / "c.pt", calibration, centre=False)
    fp32 = export_checkpoint(ckpt, tmp_path / "fp32.onnx")
    report = export_checkpoint(ckpt, quantize="int8", calibration=calibration)
    assert report.written == tmp_path / "c.int8.onnx"
    assert any(line.startswith("ok   int8 vs fp32 on 280 inputs") for line in report.lines)
    model = onnx.load(report.written)
    ops = {n.op_type for n in model.graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    assert report.written.stat().st_size < fp32.written.stat().st_size / 2

    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["sli.quantization"] == "int8"
    assert meta["sli.obs_spec"] == "v1" and meta["sli.arch"] == "compact"
    assert meta["sli.calibration_sha256"] == hashlib.sha256(calibration.read_bytes()).hexdigest()
    assert meta["sli.calibration_count"] == "24"
    assert float(meta["sli.int8_beep_agreement"]) >= 0.99
    assert 0.0 < float(meta["sli.int8_max_action_error"]) < 0.05

    probes = verification_probes(count=20, seed=5)
    int8 = ort.InferenceSession(str(report.written))
    ref = ort.InferenceSession(str(fp32.written))
    for i in range(20):
        feeds = {k: probes[k][i : i + 1] for k in INPUT_NAMES}
        (a8, b8), (a32, b32) = int8.run(None, feeds), ref.run(None, feeds)
        assert np.abs(a8 - a32).max() < 0.05 and np.abs(b8 - b32).max() < 0.05


def test_int8_below_the_agreement_bar_needs_force(tmp_path, calibration, capsys):
    ckpt = checkpoint_with_beep_margin(tmp_path / "c.pt", calibration, centre=True)
    out = tmp_path / "q.onnx"
    args = [str(ckpt), "-o", str(out), "--quantize", "int8", "--calibration", str(calibration)]
    assert export_main(args) == 1
    report = capsys.readouterr().out
    assert "FAIL int8 vs fp32" in report and "int8 model refused" in report
    assert not out.exists()

    assert export_main([*args, "--force"]) == 0
    assert "written because of --force" in capsys.readouterr().out
    meta = {p.key: p.value for p in onnx.load(out).metadata_props}
    assert float(meta["sli.int8_beep_agreement"]) < 0.99
