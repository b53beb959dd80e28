"""The exported policy (ONNX) on onnxruntime, set up for a real-time loop on one core.

One intra-op and one inter-op thread, sequential execution and no spinning: the loop owns its
core and must not share it with busy-waiting pool threads. Inputs and outputs go through IO
binding: the model reads the observation builder's preallocated arrays in place and writes its
outputs into buffers preallocated here, so a tick allocates nothing on either side.

A model is refused at load, with a one-line PolicyError, unless it is an ONNX model whose
`metadata_props` say it implements the observation spec this runtime builds (docs/export.md)
and whose input and output names and shapes are those of that spec.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import onnxruntime as ort

from sli.runtime.observation import Observation
from sli.spec import INPUT_NAMES, OUTPUT_NAMES, SPEC_V1, ObsSpec

DEFAULT_MODEL = Path(__file__).resolve().parent / "models" / "default.onnx"  # see MODEL_CARD.md
SPEC_KEY = "sli.obs_spec"
ACTION_SHAPE = (1, 2)
BEEP_SHAPE = (1, 1)


class PolicyError(RuntimeError):
    """A model that cannot be used; the message is one line for users."""


def session_options() -> ort.SessionOptions:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.add_session_config_entry("session.inter_op.allow_spinning", "0")
    options.log_severity_level = 3  # errors only: optimizer notices are not for robot users
    return options


class Policy:
    """A loaded, validated model. Create it with `Policy.load()`."""

    def __init__(self, session: ort.InferenceSession, spec: ObsSpec, metadata: dict[str, str]):
        self.spec = spec
        self.metadata = metadata
        self._session = session
        self._action = np.zeros(ACTION_SHAPE, np.float32)
        self._beep = np.zeros(BEEP_SHAPE, np.float32)
        self._binding = session.io_binding()
        # OrtValues over numpy memory: ORT writes the outputs straight into these buffers.
        for name, buffer in zip(OUTPUT_NAMES, (self._action, self._beep), strict=True):
            self._binding.bind_ortvalue_output(name, ort.OrtValue.ortvalue_from_numpy(buffer))
        self._bound: tuple[np.ndarray, ...] = ()

    @classmethod
    def load(cls, path: str | Path, spec: ObsSpec = SPEC_V1) -> Policy:
        """Open and validate a model; PolicyError (one line) when it cannot drive this runtime."""
        path = Path(path)
        if not path.exists():
            raise PolicyError(f"model not found: {path}")
        if not path.is_file():
            raise PolicyError(f"model is not a file: {path}")
        try:
            data = path.read_bytes()
            session = ort.InferenceSession(
                data, sess_options=session_options(), providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime raises several unrelated types for bad files
            raise PolicyError(f"not a usable ONNX model: {path} ({_first_line(exc)})") from None
        props = dict(session.get_modelmeta().custom_metadata_map)
        _check_metadata(props, spec, path)
        _check_io(session, spec, path)
        metadata = {
            **props,
            "path": str(path.resolve()),
            "file_sha256": hashlib.sha256(data).hexdigest(),
        }
        policy = cls(session, spec, metadata)
        try:  # a graph that loads but cannot run is refused now, not at the first tick
            policy.run(_zero_observation(spec))
        except Exception as exc:
            raise PolicyError(
                f"model failed a test inference: {path} ({_first_line(exc)})"
            ) from None
        return policy

    def run(self, obs: Observation) -> tuple[float, float, float]:
        """(v, ω, beep probability) for one observation, as the model outputs them (the safety
        supervisor clamps and checks them)."""
        arrays = (obs.sensor_map, obs.ped_map, obs.goal)
        bound = self._bound
        if len(bound) != 3 or any(a is not b for a, b in zip(arrays, bound, strict=True)):
            self._bind_inputs(arrays)
        self._session.run_with_iobinding(self._binding)
        action = self._action
        return float(action[0, 0]), float(action[0, 1]), float(self._beep[0, 0])

    def _bind_inputs(self, arrays: tuple[np.ndarray, ...]) -> None:
        """Bind the model inputs to these arrays (once per builder: they are reused)."""
        shapes = (self.spec.sensor_shape, self.spec.ped_shape, self.spec.goal_shape)
        for name, array, shape in zip(INPUT_NAMES, arrays, shapes, strict=True):
            if array.shape != shape or array.dtype != np.float32 or not array.flags.c_contiguous:
                raise ValueError(f"{name} must be C-contiguous float32 {shape}")
            self._binding.bind_ortvalue_input(name, ort.OrtValue.ortvalue_from_numpy(array))
        self._bound = arrays


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    text = lines[0] if lines else type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _check_metadata(props: dict[str, str], spec: ObsSpec, path: Path) -> None:
    version = props.get(SPEC_KEY)
    if version is None:
        raise PolicyError(f"model has no {SPEC_KEY} metadata (not an sli-export model): {path}")
    if version != spec.version:
        raise PolicyError(
            f"model uses observation spec {version!r}, this runtime implements {spec.version!r}:"
            f" {path}"
        )
    for key, expected in spec.to_metadata().items():
        if key == SPEC_KEY:
            continue
        found = props.get(key)
        if found is None:
            raise PolicyError(f"model metadata lacks {key} (spec {spec.version} needs it): {path}")
        if not _same_numbers(found, expected):
            raise PolicyError(
                f"model metadata {key}={found!r} does not match spec {spec.version}"
                f" ({expected!r}): {path}"
            )


def _same_numbers(found: str, expected: str) -> bool:
    """Comma-separated numbers equal to within rounding ("0.125" vs "1.25e-1")."""
    try:
        a = [float(x) for x in found.split(",")]
    except ValueError:
        return False
    b = [float(x) for x in expected.split(",")]
    return len(a) == len(b) and all(
        math.isclose(x, y, rel_tol=1e-9, abs_tol=1e-12) for x, y in zip(a, b, strict=True)
    )


def _check_io(session: ort.InferenceSession, spec: ObsSpec, path: Path) -> None:
    expected = {
        "input": dict(
            zip(INPUT_NAMES, (spec.sensor_shape, spec.ped_shape, spec.goal_shape), strict=True)
        ),
        "output": dict(zip(OUTPUT_NAMES, (ACTION_SHAPE, BEEP_SHAPE), strict=True)),
    }
    for kind, args in (("input", session.get_inputs()), ("output", session.get_outputs())):
        want = expected[kind]
        names = [a.name for a in args]
        if sorted(names) != sorted(want):
            raise PolicyError(
                f"model {kind}s are {names}, spec {spec.version} needs {list(want)}: {path}"
            )
        for arg in args:
            if arg.type != "tensor(float)":
                raise PolicyError(f"model {kind} {arg.name} is {arg.type}, not float32: {path}")
            if not _shape_matches(arg.shape, want[arg.name]):
                raise PolicyError(
                    f"model {kind} {arg.name} has shape {list(arg.shape)},"
                    f" spec {spec.version} needs {list(want[arg.name])}: {path}"
                )


def _shape_matches(shape: list, want: tuple[int, ...]) -> bool:
    """Exact, except that the batch dimension may be symbolic (a dynamic-batch export)."""
    if len(shape) != len(want):
        return False
    batch_ok = shape[0] == want[0] or not isinstance(shape[0], int)
    return batch_ok and all(d == w for d, w in zip(shape[1:], want[1:], strict=True))


def _zero_observation(spec: ObsSpec) -> Observation:
    return Observation(
        np.zeros(spec.sensor_shape, np.float32),
        np.zeros(spec.ped_shape, np.float32),
        np.zeros(spec.goal_shape, np.float32),
    )
