"""Export: checkpoint -> ONNX -> onnxruntime, parity with torch, metadata, refusal to write a
model that fails verification, and torch-free use of the result."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from sli.export import build as export_build
from sli.export import export_checkpoint
from sli.export.cli import main as export_main
from sli.export.onnx_export import set_metadata
from sli.export.probes import structured_probes, verification_probes
from sli.export.verify import run_torch
from sli.models import build_networks, load_checkpoint, make_provenance, save_checkpoint
from sli.models.atomic import atomic_write
from sli.spec import INPUT_NAMES, OUTPUT_NAMES, SPEC_V1


def write_checkpoint(path: Path, arch: str, seed: int = 0, gain: float = 1.0) -> Path:
    """A seeded checkpoint; `gain` scales both output layers so outputs spread over their
    ranges and parity is tested on outputs that actually differ from input to input."""
    planner, interaction = build_networks(arch, seed)
    with torch.no_grad():
        planner.mean_head.weight.mul_(gain)
        interaction.out.weight.mul_(gain)
    save_checkpoint(path, planner, interaction, make_provenance("pytest", seed, {"reward": 1.5}))
    return path


@pytest.fixture(scope="module")
def compact_export(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("compact")
    ckpt = write_checkpoint(tmp / "compact.pt", "compact", seed=1)
    report = export_checkpoint(ckpt, tmp / "compact.onnx")
    assert report.written == tmp / "compact.onnx", report.lines
    return ckpt, tmp / "compact.onnx"


def test_paper_round_trip_matches_torch(tmp_path):
    ckpt = write_checkpoint(tmp_path / "paper.pt", "paper", seed=2, gain=300.0)
    report = export_checkpoint(ckpt)  # default output: beside the checkpoint
    assert report.written == tmp_path / "paper.onnx"
    assert any("onnxruntime vs torch on 256 inputs" in line for line in report.lines)

    session = ort.InferenceSession(str(report.written), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == list(INPUT_NAMES)
    assert [o.name for o in session.get_outputs()] == list(OUTPUT_NAMES)
    assert [i.shape for i in session.get_inputs()] == [
        list(SPEC_V1.sensor_shape),
        list(SPEC_V1.ped_shape),
        list(SPEC_V1.goal_shape),
    ]
    probes = verification_probes(count=40, seed=3)
    expected = run_torch(load_checkpoint(ckpt).fused(), probes)
    for i in range(40):
        action, beep = session.run(None, {k: probes[k][i : i + 1] for k in INPUT_NAMES})
        np.testing.assert_allclose(action, expected["action"][i : i + 1], atol=1e-4, rtol=0)
        np.testing.assert_allclose(beep, expected["beep"][i : i + 1], atol=1e-4, rtol=0)
    assert np.ptp(expected["action"][:, 0]) > 0.05 and np.ptp(expected["beep"]) > 0.05


def test_metadata_describes_spec_checkpoint_and_provenance(compact_export):
    ckpt, model_path = compact_export
    meta = ort.InferenceSession(str(model_path)).get_modelmeta().custom_metadata_map
    assert {k: meta[k] for k in SPEC_V1.to_metadata()} == {
        "sli.obs_spec": "v1",
        "sli.map_size": "48",
        "sli.resolution": "0.125",
        "sli.action_bounds": "0.0,0.6,-0.9,0.9",
        "sli.pedestrian_radius": "0.3",
    }
    assert meta["sli.checkpoint_sha256"] == hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert meta["sli.arch"] == "compact"
    assert meta["sli.batch"] == "1"
    assert meta["sli.quantization"] == "none"
    assert meta["sli.exporter"].startswith("sli-export 0.1.0")
    provenance = json.loads(meta["sli.provenance"])
    assert provenance == load_checkpoint(ckpt).provenance.to_dict()
    assert provenance["seed"] == 1 and provenance["metrics"] == {"reward": 1.5}
    networks = json.loads(meta["sli.networks"])
    assert networks["planning"]["conv_channels"] == [16, 32, 32]
    model = onnx.load(model_path)
    assert max(o.version for o in model.opset_import if o.domain in ("", "ai.onnx")) >= 17


def test_set_metadata_keeps_entries_it_does_not_touch():
    model = onnx.helper.make_model(onnx.helper.make_graph([], "g", [], []))
    onnx.helper.set_model_props(model, {"producer.note": "keep me", "sli.arch": "old"})
    set_metadata(model, {"sli.arch": "compact", "sli.batch": "1"})
    assert {p.key: p.value for p in model.metadata_props} == {
        "producer.note": "keep me",
        "sli.arch": "compact",
        "sli.batch": "1",
    }
    assert [p.key for p in model.metadata_props].count("sli.arch") == 1


def test_dynamic_batch_runs_a_whole_batch(tmp_path):
    ckpt = write_checkpoint(tmp_path / "c.pt", "compact", seed=4, gain=50.0)
    report = export_checkpoint(ckpt, tmp_path / "dyn.onnx", dynamic_batch=True)
    assert report.written is not None
    session = ort.InferenceSession(str(report.written))
    assert session.get_inputs()[0].shape[0] == "batch"
    assert session.get_modelmeta().custom_metadata_map["sli.batch"] == "dynamic"
    probes = structured_probes()
    action, beep = session.run(None, probes)
    expected = run_torch(load_checkpoint(ckpt).fused(), probes)
    assert action.shape == (len(probes["goal"]), 2)
    np.testing.assert_allclose(action, expected["action"], atol=1e-4, rtol=0)
    np.testing.assert_allclose(beep, expected["beep"], atol=1e-4, rtol=0)


def test_a_model_that_disagrees_with_torch_is_not_written(tmp_path, monkeypatch, capsys):
    real_export = export_build.export_fused

    def corrupted_export(*args, **kwargs):  # what a faulty exporter would hand back
        model = real_export(*args, **kwargs)
        biggest = max(model.graph.initializer, key=lambda t: np.prod(t.dims))
        weights = onnx.numpy_helper.to_array(biggest) * 1.5
        biggest.CopyFrom(onnx.numpy_helper.from_array(weights.astype(np.float32), biggest.name))
        return model

    monkeypatch.setattr(export_build, "export_fused", corrupted_export)
    ckpt = write_checkpoint(tmp_path / "c.pt", "compact", seed=5, gain=50.0)
    out = tmp_path / "c.onnx"
    assert export_main([str(ckpt), "-o", str(out)]) == 1
    report = capsys.readouterr().out
    assert "FAIL onnxruntime vs torch" in report and "nothing written" in report
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.pt"]


def test_atomic_write_leaves_nothing_when_interrupted(tmp_path):
    target = tmp_path / "model.onnx"
    with pytest.raises(RuntimeError), atomic_write(target) as f:
        f.write(b"partial")
        raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


RUNTIME_SIDE = """
import sys
import numpy as np
import onnxruntime as ort
session = ort.InferenceSession(sys.argv[1], providers=["CPUExecutionProvider"])
meta = session.get_modelmeta().custom_metadata_map
feeds = {i.name: np.zeros(i.shape, np.float32) for i in session.get_inputs()}
action, beep = session.run(["action", "beep"], feeds)
assert meta["sli.obs_spec"] == "v1" and action.shape == (1, 2) and beep.shape == (1, 1)
assert "torch" not in sys.modules, "torch was imported"
print("ok", float(beep[0, 0]))
"""


def test_the_exported_model_is_used_without_torch(compact_export):
    _, model_path = compact_export
    done = subprocess.run(
        [sys.executable, "-c", RUNTIME_SIDE, str(model_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("ok ")
