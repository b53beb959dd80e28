"""Policy on a real model: `sli-train init` then `sli-export`, run on a real laser scan."""

from __future__ import annotations

import gzip
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest

from sli.runtime.observation import ObservationBuilder
from sli.runtime.policy import Policy
from sli.spec import SPEC_V1

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    work = tmp_path_factory.mktemp("exported")
    checkpoint, model = work / "compact.pt", work / "compact.onnx"
    for command in (
        [BIN / "sli-train", "init", "--arch", "compact", "--seed", "3", "-o", checkpoint],
        [BIN / "sli-export", checkpoint, "-o", model],
    ):
        done = subprocess.run(command, capture_output=True, text=True, timeout=240)
        assert done.returncode == 0, done.stdout + done.stderr
    return model


@pytest.fixture(scope="module")
def real_scan(real_data):
    with gzip.open(real_data / "laser" / "intel-corrected.log.gz", "rt") as log:
        fields = next(line.split() for line in log if line.startswith("FLASER "))
    n = int(fields[1])
    ranges = np.array(fields[2 : 2 + n], np.float32)
    angles = np.radians(-90.0 + np.arange(n) * 180.0 / n).astype(np.float32)
    return ranges, angles


def test_exported_model_loads_runs_and_agrees_with_a_plain_session(exported, real_scan):
    policy = Policy.load(exported)
    meta = policy.metadata
    assert meta["sli.obs_spec"] == "v1" and meta["sli.arch"] == "compact"
    assert len(meta["sli.checkpoint_sha256"]) == 64 and "sli.provenance" in meta
    builder = ObservationBuilder()
    plain = ort.InferenceSession(str(exported), providers=["CPUExecutionProvider"])
    peds = np.array([[1.0, 0.4], [2.0, -1.0]])
    outputs = set()
    for i in range(5):
        obs = builder.build(
            *real_scan, (0.0, 0.0, 0.1 * i), peds, -peds, (3.0, 1.0), 0.2, 0.0, range_max=81.0
        )
        v, omega, beep = policy.run(obs)
        assert SPEC_V1.v_min <= v <= SPEC_V1.v_max and SPEC_V1.w_min <= omega <= SPEC_V1.w_max
        assert 0.0 <= beep <= 1.0
        action, beep_ref = plain.run(None, obs.feed())
        np.testing.assert_allclose([v, omega], action[0], rtol=1e-5, atol=1e-6)
        assert beep == pytest.approx(float(beep_ref[0, 0]), rel=1e-5, abs=1e-6)
        outputs.add((v, omega))
    assert len(outputs) == 5  # the observations differ, and so do the commands
