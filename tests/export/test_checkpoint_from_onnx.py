"""`tools/checkpoint_from_onnx.py` reads an exported model back into a checkpoint that gives
the model's outputs: the bundled model, an earlier bundled model (whose SLI predates the
distance channel) and a fresh export; what it cannot read back faithfully it refuses in one
line, writing nothing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
import torch
from locations import ROOT
from onnx import numpy_helper
from refusals import run_refused
from test_export import write_checkpoint

from sli.export import export_checkpoint
from sli.export.probes import random_probes
from sli.export.verify import make_session, run_session, run_torch
from sli.models import load_checkpoint

TOOL = ROOT / "tools" / "checkpoint_from_onnx.py"
BUNDLED = ROOT / "runtime" / "models" / "default.onnx"
THREE_CHANNEL = ROOT / "tests" / "data" / "models" / "previous_default_3ch.onnx"


def read_back(model: Path, out: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(TOOL), str(model), "-o", str(out)]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize(
    ("model", "distance_weights"),
    [(BUNDLED, "learned"), (THREE_CHANNEL, "zero")],
    ids=["bundled", "three-channel SLI"],
)
def test_a_shipped_model_reads_back_to_its_own_outputs(tmp_path, model, distance_weights):
    out = tmp_path / "back.pt"
    done = read_back(model, out)
    assert done.returncode == 0, done.stderr
    ckpt = load_checkpoint(out)
    probes = random_probes(48, seed=11)
    onnx_out = run_session(make_session(model.read_bytes()), probes)
    torch_out = run_torch(ckpt.fused(), probes)
    for name in ("action", "beep"):
        np.testing.assert_allclose(torch_out[name], onnx_out[name], atol=1e-4, rtol=0)
    assert np.ptp(onnx_out["beep"]) > 0.05  # the probes reach both decisions
    # an SLI exported without the distance channel gets it with zero weights
    nonzero = int(torch.count_nonzero(ckpt.interaction.convs[0].weight[:, 3]))
    assert (nonzero > 0) == (distance_weights == "learned")
    assert "checkpoint_from_onnx.py" in ckpt.provenance.command


def test_a_fresh_export_reads_back_to_the_same_weights(tmp_path):
    source = write_checkpoint(tmp_path / "source.pt", "compact", seed=4)
    model = export_checkpoint(source, tmp_path / "source.onnx").written
    done = read_back(model, tmp_path / "back.pt")
    assert done.returncode == 0, done.stderr
    before, after = load_checkpoint(source), load_checkpoint(tmp_path / "back.pt")
    for net in ("planner", "interaction"):
        old, new = getattr(before, net).state_dict(), getattr(after, net).state_dict()
        kept = [k for k in old if not k.startswith(("value_head.", "log_std"))]
        assert all(torch.equal(old[k], new[k]) for k in kept), net


def _tampered(tmp_path: Path, change) -> Path:
    model = onnx.load(str(BUNDLED))
    change(model)
    path = tmp_path / "tampered.onnx"
    onnx.save(model, str(path))
    return path


def _set_meta(model: onnx.ModelProto, key: str, value: str | None) -> None:
    props = [p for p in model.metadata_props if p.key != key]
    del model.metadata_props[:]
    model.metadata_props.extend(props)
    if value is not None:
        model.metadata_props.add(key=key, value=value)


def _shift_bounds(model: onnx.ModelProto) -> None:
    """A constant of the graph that the networks rebuild from their own spec."""
    for init in model.graph.initializer:
        if init.name == "planner.action_low":
            init.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(init) + 0.1, init.name))


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (lambda m: _set_meta(m, "sli.networks", None), ("no sli.networks metadata",)),
        (
            lambda m: _set_meta(
                m,
                "sli.networks",
                '{"interaction": {"conv_channels": [8, 16, 16], "fc_width": 32},'
                ' "planning": {"conv_channels": [16, 32, 32], "fc_widths": [128, 128, 128],'
                ' "log_std_init": -0.5}}',
            ),
            ("interaction weight fc.weight is [64, 578], not [32, 578]",),
        ),
        (
            lambda m: _set_meta(m, "sli.networks", '{"planning": {"conv_channels": [16]}}'),
            ("sli.networks metadata: PlanningConfig lacks",),
        ),
        (_shift_bounds, ("rebuilt networks differ from the model", "|Δaction| 1.00e-01")),
    ],
)
def test_a_model_that_does_not_read_back_is_refused(tmp_path, change, words):
    out = tmp_path / "out.pt"
    done = read_back(_tampered(tmp_path, change), out)
    run_refused(done, "checkpoint_from_onnx", "tampered.onnx", *words)
    assert not out.exists()


def test_a_file_that_is_not_onnx_or_not_there_is_refused(tmp_path):
    junk = tmp_path / "junk.onnx"
    junk.write_text("not a model\n")
    out = tmp_path / "out.pt"
    run_refused(read_back(junk, out), "checkpoint_from_onnx", "junk.onnx", "not an ONNX model")
    missing = tmp_path / "missing.onnx"
    run_refused(read_back(missing, out), "checkpoint_from_onnx", "missing.onnx", "No such file")
    assert not out.exists()
