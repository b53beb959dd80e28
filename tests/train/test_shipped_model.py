"""The bundled default model: small, accepted by the runtime (onnxruntime), and it drives the
simulated robot to its goal in an empty scene."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from sli.runtime.policy import Policy
from sli.sim.params import SimParams
from sli.train.evaluate import run_episode
from sli.train.model_planner import DEFAULT_MODEL, ModelPlanner

EMPTY = dataclasses.replace(SimParams(), n_pedestrians=0, random_obstacles=0)


def test_default_model_is_small_and_loads_in_the_runtime():
    assert DEFAULT_MODEL.is_file()
    assert DEFAULT_MODEL.stat().st_size <= 10 * 1024 * 1024
    policy = Policy.load(DEFAULT_MODEL)
    assert policy.metadata["sli.obs_spec"] == "v1"
    provenance = json.loads((DEFAULT_MODEL.with_suffix(".json")).read_text())
    assert provenance["file_sha256"] == policy.metadata["file_sha256"]


def test_default_model_reaches_the_goal_in_an_empty_scene():
    planner = ModelPlanner()
    outcomes = []
    for scenario, seed in (("random", 0), ("random", 1), ("circular", 2)):
        record = run_episode(scenario, seed, EMPTY, planner, "sli")
        outcomes.append(record.outcome)
        assert record.beep_steps == 0, "nobody to beep at"
    assert outcomes == ["success"] * 3


def test_default_model_outputs_are_in_bounds():
    planner = ModelPlanner()
    from sli.sim.scenarios import make_world

    world = make_world("circular", 5, SimParams())
    v, omega, beep = planner(world)
    assert 0.0 <= v <= 0.6 and -0.9 <= omega <= 0.9 and 0.0 <= beep <= 1.0
    assert np.isfinite([v, omega, beep]).all()
