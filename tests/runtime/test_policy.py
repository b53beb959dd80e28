"""Policy: real onnxruntime sessions on small models built with onnx.helper, valid and invalid."""

from __future__ import annotations

import hashlib
import subprocess
import sys
import textwrap

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from sli.runtime.observation import ObservationBuilder
from sli.runtime.policy import Policy, PolicyError
from sli.spec import SPEC_V1, ObsSpec

SHAPES = {
    "sensor_map": [1, 1, 48, 48],
    "ped_map": [1, 3, 48, 48],
    "goal": [1, 5],
    "action": [1, 2],
    "beep": [1, 1],
}


def make_model(
    path, metadata=None, shapes=None, rename=None, elem_type=TensorProto.FLOAT, failing=False
):
    """A spec-v1-shaped model whose outputs can be checked by hand: action = goal[:, 0:2],
    beep = sigmoid(mean(ped_map)). `failing`: beep reads past the end of ped_map (loads, then
    fails when run)."""
    shapes = {**SHAPES, **(shapes or {})}
    names = {n: (rename or {}).get(n, n) for n in SHAPES}

    def info(name):
        return helper.make_tensor_value_info(names[name], elem_type, shapes[name])

    consts = {"c0": [0], "c1": [1], "c2": [2], "shape11": [1, 1], "far": [[100000]]}
    inits = [numpy_helper.from_array(np.array(v, np.int64), k) for k, v in consts.items()]
    nodes = [helper.make_node("Slice", [names["goal"], "c0", "c2", "c1"], [names["action"]])]
    if failing:
        nodes += [
            helper.make_node("Flatten", [names["ped_map"]], ["flat"]),
            helper.make_node("GatherElements", ["flat", "far"], [names["beep"]], axis=1),
        ]
    else:
        nodes += [
            helper.make_node("ReduceMean", [names["ped_map"]], ["mean"], keepdims=0),
            helper.make_node("Reshape", ["mean", "shape11"], ["mean11"]),
            helper.make_node("Sigmoid", ["mean11"], [names["beep"]]),
        ]
    graph = helper.make_graph(
        nodes,
        "test_policy",
        [info("sensor_map"), info("ped_map"), info("goal")],
        [info("action"), info("beep")],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    entries = SPEC_V1.to_metadata() if metadata is None else metadata
    for key, value in entries.items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, path)
    return path


@pytest.fixture
def model(tmp_path):
    return make_model(tmp_path / "policy.onnx")


def test_runs_and_reads_the_builders_arrays_every_tick(model):
    policy = Policy.load(model)
    builder = ObservationBuilder()
    obs = builder.build(None, None, (0.0, 0.0, 0.0), None, None, (2.0, 1.0), 0.0, 0.0)
    v, omega, beep = policy.run(obs)
    assert (v, omega) == (2.0, 1.0)
    assert beep == pytest.approx(0.5)  # empty pedestrian map: sigmoid(0)
    # the builder overwrites the same arrays; the bound model must see the new values
    peds = np.array([[1.0, 0.0]])
    obs = builder.build(None, None, (0.0, 0.0, 0.0), peds, None, (3.0, -1.0), 0.0, 0.0)
    v, omega, beep = policy.run(obs)
    assert (v, omega) == (3.0, -1.0)
    assert beep == pytest.approx(1 / (1 + np.exp(-16 / (3 * 48 * 48))), rel=1e-5)
    # another observation's arrays are bound in their turn
    kept = obs.copy()
    builder.build(None, None, (0.0, 0.0, 0.0), None, None, (0.5, 0.25), 0.0, 0.0)
    assert policy.run(kept)[:2] == (3.0, -1.0)
    assert policy.run(builder.observation)[:2] == (0.5, 0.25)


def test_metadata_for_telemetry(model):
    policy = Policy.load(model)
    assert policy.metadata["sli.obs_spec"] == "v1"
    assert policy.metadata["sli.action_bounds"] == "0.0,0.6,-0.9,0.9"
    assert policy.metadata["file_sha256"] == hashlib.sha256(model.read_bytes()).hexdigest()
    assert policy.metadata["path"] == str(model.resolve())


def test_session_is_single_threaded_without_spinning(model):
    options = Policy.load(model)._session.get_session_options()
    assert options.intra_op_num_threads == 1 and options.inter_op_num_threads == 1
    assert options.get_session_config_entry("session.intra_op.allow_spinning") == "0"


def test_dynamic_batch_export_is_accepted(tmp_path):
    shapes = {n: ["batch", *s[1:]] for n, s in SHAPES.items()}
    policy = Policy.load(make_model(tmp_path / "dyn.onnx", shapes=shapes))
    obs = ObservationBuilder().build(None, None, (0, 0, 0), None, None, (1.0, 2.0), 0, 0)
    assert policy.run(obs)[:2] == (1.0, 2.0)


def test_numbers_may_be_written_differently(tmp_path):
    meta = {**SPEC_V1.to_metadata(), "sli.resolution": "1.25e-1", "sli.map_size": "48.0"}
    Policy.load(make_model(tmp_path / "m.onnx", metadata=meta))


def refused(path, *match, spec=SPEC_V1):
    with pytest.raises(PolicyError) as info:
        Policy.load(path, spec=spec)
    message = str(info.value)
    assert "\n" not in message and str(path) in message
    for text in match:
        assert text in message, message
    return message


def test_missing_file_and_directory(tmp_path):
    refused(tmp_path / "nope.onnx", "model not found")
    refused(tmp_path, "not a file")


@pytest.mark.parametrize(
    "content", [b"", b"\x00garbage\xff" * 100, b"ir_version: 8\n", b"PK\x03\x04zip"]
)
def test_garbage_bytes(tmp_path, content):
    path = tmp_path / "bad.onnx"
    path.write_bytes(content)
    refused(path, "not a usable ONNX model")


def test_truncated_model(tmp_path, model):
    path = tmp_path / "cut.onnx"
    path.write_bytes(model.read_bytes()[:200])
    refused(path, "not a usable ONNX model")


def test_no_spec_metadata(tmp_path):
    refused(make_model(tmp_path / "m.onnx", metadata={}), "no sli.obs_spec")


def test_unknown_spec(tmp_path):
    meta = {**SPEC_V1.to_metadata(), "sli.obs_spec": "v2"}
    refused(make_model(tmp_path / "m.onnx", metadata=meta), "'v2'", "implements 'v1'")


def test_runtime_with_another_spec_refuses_a_v1_model(model):
    refused(model, "implements 'v9'", spec=ObsSpec(version="v9"))


@pytest.mark.parametrize(
    "key,value",
    [
        ("sli.map_size", "64"),
        ("sli.resolution", "0.1"),
        ("sli.action_bounds", "0.0,0.8,-0.9,0.9"),
        ("sli.action_bounds", "0.0,0.6,-0.9"),
        ("sli.action_bounds", "slow,fast"),
        ("sli.pedestrian_radius", "0.25"),
    ],
)
def test_spec_metadata_mismatch(tmp_path, key, value):
    meta = {**SPEC_V1.to_metadata(), key: value}
    refused(make_model(tmp_path / "m.onnx", metadata=meta), key, "does not match")


def test_spec_metadata_missing_key(tmp_path):
    meta = {k: v for k, v in SPEC_V1.to_metadata().items() if k != "sli.pedestrian_radius"}
    refused(make_model(tmp_path / "m.onnx", metadata=meta), "lacks sli.pedestrian_radius")


@pytest.mark.parametrize(
    "shapes,match",
    [
        ({"sensor_map": [1, 1, 64, 64]}, "input sensor_map has shape [1, 1, 64, 64]"),
        ({"ped_map": [1, 2, 48, 48]}, "input ped_map"),
        ({"goal": [1, 4]}, "input goal"),
        ({"goal": [2, 5]}, "input goal"),
        ({"action": [1, 3]}, "output action"),
        ({"beep": [1, 2]}, "output beep"),
    ],
)
def test_wrong_shapes(tmp_path, shapes, match):
    path = tmp_path / "m.onnx"
    make_model(path, shapes=shapes)
    refused(path, match)


@pytest.mark.parametrize(
    "rename,match",
    [({"goal": "target"}, "model inputs are"), ({"beep": "honk"}, "model outputs are")],
)
def test_wrong_names(tmp_path, rename, match):
    refused(make_model(tmp_path / "m.onnx", rename=rename), match, "needs")


def test_wrong_element_type(tmp_path):
    refused(make_model(tmp_path / "m.onnx", elem_type=TensorProto.DOUBLE), "not float32")


def test_model_that_cannot_run(tmp_path):
    refused(make_model(tmp_path / "m.onnx", failing=True), "failed a test inference")


def test_observation_of_the_wrong_shape_is_a_programming_error(model):
    policy = Policy.load(model)
    obs = ObservationBuilder(spec=ObsSpec(map_size=32)).build(
        None, None, (0, 0, 0), None, None, None, 0, 0
    )
    with pytest.raises(ValueError, match="sensor_map must be C-contiguous float32"):
        policy.run(obs)


def test_runtime_modules_never_import_torch(model):
    # A fresh interpreter that does a full tick's work with every module of this package.
    script = textwrap.dedent(
        f"""
        import sys
        import numpy as np
        from sli.runtime.arbiter import BeepArbiter
        from sli.runtime.goal import parse_goal, goal_reached
        from sli.runtime.interaction import parse_interaction
        from sli.runtime.observation import ObservationBuilder
        from sli.runtime.policy import Policy
        from sli.runtime.safety import SafetyConfig, SafetySupervisor
        from sli.drivers.base import Odometry, SafetyInputs, Scan
        policy = Policy.load({str(model)!r})
        goal = parse_goal("2,1")
        angles = np.linspace(-2.35, 2.35, 1081, dtype=np.float32)
        scan = Scan(np.full(1081, 2.0, np.float32), angles, 0, 0.1, 30.0)
        odom = Odometry(0.0, 0.0, 0.0, 0.0, 0.0, 0)
        obs = ObservationBuilder().build_from(scan, odom, None, goal)
        v, w, p = policy.run(obs)
        beep = BeepArbiter().update(0, p)
        rule = BeepArbiter(interaction=parse_interaction("fd:1.0")).update(0, 0.0, np.zeros((1, 2)))
        cmd = SafetySupervisor(SafetyConfig()).update(
            0, v, w, scan=scan, odometry=odom, tracks=None, safety=SafetyInputs(),
            goal_reached=goal_reached(goal, (0.0, 0.0, 0.0)),
        )
        print(cmd.reasons, beep, rule, "torch" in sys.modules)
        """
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "False", out.stdout
