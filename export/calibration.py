"""Observations that int8 quantization calibrates on, from three sources: `.npz` files of
observations, `sli-record` recordings (real laser scans), and simulator episodes driven by the
FP32 model itself (the states the robot will be in). Recordings and episodes go through the
runtime's observation builder, so every source is exactly what the policy sees.

A recording has no pedestrian tracker and no goal: its pedestrian map is empty and each
observation gets a goal 2 m from the robot at a bearing that cycles through ahead, both sides
and behind, so the goal branch sees its whole range.

`.npz` format (all arrays floating point, cast to float32; other arrays are ignored):

    sensor_map  [N, 1, 48, 48]   values in [0, 1]
    ped_map     [N, 3, 48, 48]   channel 0 in [0, 1]
    goal        [N, 5]

i.e. N observations of spec v1 stacked along axis 0, exactly what the policy sees at runtime.
Write one with `numpy.savez(path, sensor_map=..., ped_map=..., goal=...)`.
"""

from __future__ import annotations

import hashlib
import io
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sli.drivers.base import RobotError
from sli.drivers.replay_robot import ReplayRobot
from sli.export.probes import Batch, concat
from sli.models.atomic import atomic_write
from sli.runtime.observation import Observation, ObservationBuilder
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.spec import INPUT_NAMES, ObsSpec
from sli.train.evaluate import run_world
from sli.train.model_planner import ModelPlanner

RECORDING_SUFFIX = ".mcap"
RECORDING_PERIOD_NS = 100_000_000  # one observation per 0.1 s of recording at most
RECORDING_GOAL_DISTANCE = 2.0  # m
RECORDING_GOAL_BEARINGS = (0.0, math.pi / 3, -math.pi / 3, math.pi / 2, -math.pi / 2, math.pi)
# Away from evaluation (0..), collection (1,000,000..), PPO and label seeds (1,700,000..).
SIM_SEED_BASE = 3_000_000
SIM_SCENARIOS = ("random", "circular")
SIM_EVERY = 4  # keep every 4th control step: consecutive steps look alike
SIM_INTERACTION = "sli"


class CalibrationError(ValueError):
    """A calibration file that cannot be used; one-line message."""


@dataclass(frozen=True)
class Calibration:
    observations: Batch
    sha256: str  # of the file's bytes

    @property
    def count(self) -> int:
        return len(self.observations[INPUT_NAMES[0]])


def load_calibration(path: str | Path, spec: ObsSpec) -> Calibration:
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such file")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read ({e.strerror})") from None
    try:
        archive = np.load(io.BytesIO(data), allow_pickle=False)
    except (OSError, EOFError, ValueError, zipfile.BadZipFile):
        raise CalibrationError(f"{path}: not an .npz archive") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise CalibrationError(f"{path}: not an .npz archive (a single array)")
    with archive:
        if missing := [k for k in INPUT_NAMES if k not in archive.files]:
            raise CalibrationError(f"{path}: lacks arrays {', '.join(missing)}")
        try:
            arrays = {k: archive[k] for k in INPUT_NAMES}
        except ValueError:  # object arrays need pickle, which a data file has no business with
            raise CalibrationError(f"{path}: holds pickled objects (refused)") from None
        except (OSError, EOFError, zipfile.BadZipFile):
            raise CalibrationError(f"{path}: corrupt .npz archive") from None
    return Calibration(_validate(path, arrays, spec), hashlib.sha256(data).hexdigest())


def _validate(path: Path, arrays: dict[str, np.ndarray], spec: ObsSpec) -> Batch:
    shapes = {"sensor_map": spec.sensor_shape, "ped_map": spec.ped_shape}
    shapes["goal"] = spec.goal_shape
    count = len(arrays["sensor_map"]) if arrays["sensor_map"].ndim else 0
    if count < 1:
        raise CalibrationError(f"{path}: holds no observations")
    out: Batch = {}
    for name, array in arrays.items():
        want = (count, *shapes[name][1:])
        if array.shape != want:
            raise CalibrationError(
                f"{path}: {name} has shape {list(array.shape)}, need {list(want)}"
            )
        if not np.issubdtype(array.dtype, np.floating):
            raise CalibrationError(f"{path}: {name} has dtype {array.dtype}, need floating point")
        if not np.isfinite(array).all():
            raise CalibrationError(f"{path}: {name} holds NaN/Inf values")
        out[name] = np.ascontiguousarray(array, dtype=np.float32)
    for name, values in (("sensor_map", out["sensor_map"]), ("ped_map", out["ped_map"][:, 0])):
        if values.min() < 0.0 or values.max() > 1.0:
            raise CalibrationError(f"{path}: {name} occupancy values outside [0, 1]")
    return out


def load_calibration_sources(paths: list[Path], spec: ObsSpec) -> list[tuple[str, Batch]]:
    """Every `.npz` file and `.mcap` recording, validated, as (what it is, observations)."""
    sources = []
    for path in paths:
        if path.suffix == RECORDING_SUFFIX:
            batch = recording_observations(path, spec)
            sources.append((f"recording {path}", batch))
        else:
            sources.append((f"file {path}", load_calibration(path, spec).observations))
    return sources


def recording_observations(path: Path, spec: ObsSpec) -> Batch:
    """One observation per new laser scan of a recording, at most one per 0.1 s."""
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    try:
        robot = ReplayRobot(path)
        robot.start()
    except RobotError as e:
        raise CalibrationError(f"{path}: {e}") from None
    builder = ObservationBuilder(spec)
    kept: list[Observation] = []
    last_stamp, now_ns = None, 0
    try:
        while not robot.finished():
            robot.poll(now_ns)
            now_ns += RECORDING_PERIOD_NS
            scan = robot.scan()
            if scan is None or scan.stamp_ns == last_stamp:
                continue
            last_stamp = scan.stamp_ns
            odom = robot.odometry()
            x, y, yaw = (odom.x, odom.y, odom.yaw) if odom is not None else (0.0, 0.0, 0.0)
            bearing = yaw + RECORDING_GOAL_BEARINGS[len(kept) % len(RECORDING_GOAL_BEARINGS)]
            goal = (
                x + RECORDING_GOAL_DISTANCE * math.cos(bearing),
                y + RECORDING_GOAL_DISTANCE * math.sin(bearing),
            )
            kept.append(builder.build_from(scan, odom, None, goal).copy())
    finally:
        robot.close()
    if not kept:
        raise CalibrationError(f"{path}: holds no laser scans to calibrate on")
    return _stack(kept)


class _KeepingPlanner:
    """The model as `sli-eval` drives it, keeping every `SIM_EVERY`th observation."""

    def __init__(self, model: ModelPlanner) -> None:
        self.model = model
        self.kept: list[Observation] = []
        self._steps = 0

    def __call__(self, world: World) -> tuple[float, float, float]:
        obs = self.model.observer.observe(world)
        if self._steps % SIM_EVERY == 0:
            self.kept.append(obs.copy())
        self._steps += 1
        return self.model.policy.run(obs)


def simulator_observations(model: Path, episodes: int) -> Batch:
    """Observations of `episodes` simulator episodes (scenarios alternating, seeds of their own)
    driven by `model` with the SLI interaction, through `sli-eval`'s episode runner."""
    planner = _KeepingPlanner(ModelPlanner(model))
    for i in range(episodes):
        world = make_world(SIM_SCENARIOS[i % len(SIM_SCENARIOS)], SIM_SEED_BASE + i, SimParams())
        run_world(world, planner, SIM_INTERACTION)
    return _stack(planner.kept)


def observations_sha256(batch: Batch) -> str:
    """Identifies a calibration set: sha256 of its float32 arrays in input order."""
    digest = hashlib.sha256()
    for name in INPUT_NAMES:
        digest.update(np.ascontiguousarray(batch[name], np.float32).tobytes())
    return digest.hexdigest()


def _stack(observations: list[Observation]) -> Batch:
    return concat(*(o.feed() for o in observations))


def save_calibration(path: str | Path, batch: Batch) -> None:
    """Write observations in the calibration format (for recorders and tests)."""
    with atomic_write(path) as f:
        np.savez(f, **{k: np.asarray(batch[k], np.float32) for k in INPUT_NAMES})
