"""`sli-export --int8`: calibration on files, a real recording and simulator episodes,
per-channel weights, and the gate (output parity and closed loop against the FP32 source) that
decides whether the int8 model is written. Episode counts are small here; the default is 500."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from locations import DATA
from onnx import numpy_helper
from test_export_cli import assert_refused, run

from sli.export import export_checkpoint, save_calibration
from sli.export.cli import main as export_main
from sli.export.gate import closed_loop_gate
from sli.export.pipeline import Int8Options
from sli.export.probes import concat, random_probes, structured_probes, verification_probes
from sli.models import build_networks, make_provenance, save_checkpoint
from sli.spec import INPUT_NAMES

RECORDING = DATA / "olin_urg04lx.mcap"  # real URG-04LX scans


@pytest.fixture(scope="module")
def calibration(tmp_path_factory):
    path = tmp_path_factory.mktemp("calib") / "observations.npz"
    save_calibration(path, concat(structured_probes(), random_probes(13, seed=21)))
    return path


def checkpoint_with_beep_margin(path, calibration_path, beep: str):
    """A compact checkpoint whose beep probability either sits on the 0.5 threshold for half
    the inputs (beep="centre": int8 rounding flips many decisions) or is far above it for all
    (beep="always": int8 and FP32 agree)."""
    planner, interaction = build_networks("compact", seed=9)
    with np.load(calibration_path) as archive:
        evaluated = concat({k: archive[k] for k in INPUT_NAMES}, verification_probes())
    sensor, peds, goal = (torch.from_numpy(evaluated[k]) for k in INPUT_NAMES)
    with torch.no_grad():
        logits = interaction(peds, planner.action_mean(sensor, peds, goal))
        gap = logits[:, 1] - logits[:, 0]  # > 0 means beep
        interaction.out.bias[1] -= gap.median() if beep == "centre" else gap.min() - 4.0
    save_checkpoint(path, planner, interaction, make_provenance("pytest", 9))
    return path


@pytest.fixture(scope="module")
def beeping_fp32(tmp_path_factory, calibration):
    """The FP32 model of a network that always wants to beep."""
    folder = tmp_path_factory.mktemp("fp32")
    ckpt = checkpoint_with_beep_margin(folder / "c.pt", calibration, beep="always")
    return export_checkpoint(ckpt, folder / "beeping.onnx").written


def test_int8_model_passes_the_gate_and_is_written(tmp_path, calibration, beeping_fp32):
    options = Int8Options((calibration, RECORDING), sim_episodes=1, gate_episodes=2)
    report = export_checkpoint(beeping_fp32, tmp_path / "q.onnx", int8=options)
    assert report.written == tmp_path / "q.onnx" and report.refused is None, report.lines
    counts = [int(line.split()[1]) for line in report.lines if line.startswith("calibration:")]
    assert counts[:2] == [24, 178] and counts[2] > 0  # file, recording, simulator episode
    assert any(line.startswith("ok   int8 vs fp32 on") for line in report.lines)
    closed_loop = [line for line in report.lines if "closed loop, " in line]
    assert len(closed_loop) == 6 and all(line.startswith("ok") for line in closed_loop)
    assert any("random beep rate: int8" in line for line in closed_loop)

    model = onnx.load(report.written)
    assert {"QuantizeLinear", "DequantizeLinear"} <= {n.op_type for n in model.graph.node}
    scales = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    weight_scales = [
        scales[n.input[1]]
        for n in model.graph.node
        if n.op_type == "DequantizeLinear" and n.input[0].endswith("_quantized")
    ]
    assert weight_scales and all(s.size > 1 for s in weight_scales if s.ndim)  # per channel
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["sli.quantization"] == "int8" and meta["sli.arch"] == "compact"
    assert meta["sli.calibration_count"] == str(sum(counts))
    assert len(meta["sli.calibration_sha256"]) == 64
    assert float(meta["sli.int8_beep_agreement"]) >= 0.99
    assert 0.0 < float(meta["sli.int8_max_action_error"]) < 0.05

    probes = verification_probes(count=20, seed=5)
    int8, ref = ort.InferenceSession(str(report.written)), ort.InferenceSession(str(beeping_fp32))
    for i in range(20):
        feeds = {k: probes[k][i : i + 1] for k in INPUT_NAMES}
        (a8, b8), (a32, b32) = int8.run(None, feeds), ref.run(None, feeds)
        assert np.abs(a8 - a32).max() < 0.05 and b8[0, 0] > 0.5 and b32[0, 0] > 0.5


def test_closed_loop_gate_names_the_metric_that_differs(tmp_path, beeping_fp32):
    # The same network with its beep logit pushed far down: it never beeps.
    model = onnx.load(beeping_fp32)
    bias = next(i for i in model.graph.initializer if i.name == "interaction.out.bias")
    values = numpy_helper.to_array(bias).copy()
    values[1] -= 100.0
    bias.CopyFrom(numpy_helper.from_array(values, bias.name))
    silent = tmp_path / "silent.onnx"
    onnx.save(model, silent)

    result = closed_loop_gate(beeping_fp32, silent, episodes=1, workers=1)
    failed = {(c.scenario, c.metric) for c in result.failures}
    assert {("random", "beep rate"), ("circular", "beep rate")} <= failed
    assert "beep rate: int8 0.000 vs fp32" in result.reason()


def test_int8_failing_output_parity_is_refused_naming_the_metric(tmp_path, calibration, capsys):
    ckpt = checkpoint_with_beep_margin(tmp_path / "c.pt", calibration, beep="centre")
    args = [str(ckpt), "-o", str(tmp_path / "q.onnx"), "--int8", "--calibration", str(calibration)]
    assert export_main([*args, "--calibration-episodes", "0", "--gate-episodes", "1"]) == 2
    out, err = capsys.readouterr()
    assert err.startswith("sli-export: error: int8 model refused, output parity: beep agreement")
    assert len(err.splitlines()) == 1
    assert "FAIL int8 vs fp32" in out and "closed loop" not in out
    assert {p.name for p in tmp_path.iterdir()} == {"c.pt"}


def test_fp32_model_without_int8_is_refused(tmp_path, beeping_fp32):
    done = run("sli-export", beeping_fp32, "-o", tmp_path / "again.onnx")
    assert_refused(done, tmp_path, set())
    assert "already an ONNX model" in done.stderr
