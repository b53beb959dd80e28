"""The episode runner and parallel evaluation behind `sli-eval` (and training)."""

import dataclasses
import json
import math

import numpy as np
import pytest

from sli.runtime.interaction import parse_interaction
from sli.sim.metrics import EpisodeRecord
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world
from sli.train.episode import BeepSettings, Episode, decide_beep
from sli.train.evaluate import (
    ExpertPolicy,
    evaluate,
    results_json,
    run_episode,
    run_world,
    write_json,
)

SHORT = SimParams(max_steps=60)


def straight_ahead(world):
    return 0.6, 0.0, None


def test_run_episode_is_reproducible_and_counts_beeps():
    a = run_episode("random", 3, SHORT, ExpertPolicy(), "fd:1.5")
    b = run_episode("random", 3, SHORT, ExpertPolicy(), parse_interaction("fd:1.5"))
    assert isinstance(a, EpisodeRecord) and a == b
    assert a.seed == 3 and a.scenario == "random" and 0 < a.steps <= 60
    assert 0 <= a.beep_steps <= a.steps


def test_any_planner_callable_drives_the_robot():
    world = custom_world((0.0, 0.0, 0.0), (3.0, 0.0))
    record = run_world(world, straight_ahead, "none")
    assert record.outcome == "success" and record.beep_steps == 0


def test_decide_beep_rules():
    world = custom_world((0.0, 0.0, 0.0), (9.0, 0.0), ped_pos=[(0.8, 0.0)])
    assert not decide_beep(parse_interaction("none"), world, None)
    assert decide_beep(parse_interaction("fd:1.0"), world, None)
    assert not decide_beep(parse_interaction("fd:0.5"), world, None)
    # FDV: the pedestrian stands still, so it is not faster than 0.3 m/s towards the robot.
    assert not decide_beep(parse_interaction("fdv:1.0,0.3"), world, None)
    sli = parse_interaction("sli")
    assert decide_beep(sli, world, 0.7) and not decide_beep(sli, world, 0.2)
    # Beyond SLI's reach its probability does not count.
    assert not decide_beep(parse_interaction("sli:0.5"), world, 0.7)
    with pytest.raises(ValueError, match="beep probability"):
        decide_beep(sli, world, None)


def test_fdv_beeps_for_an_approaching_pedestrian():
    world = custom_world(
        (0.0, 0.0, 0.0),
        (9.0, 0.0),
        ped_pos=[(1.6, 0.0)],
        ped_goals=[(-5.0, 0.0)],
        params=SimParams(ped_sees_robot=False),
    )
    rule = parse_interaction("fdv:1.0,0.3")
    beeps = []
    for _ in range(8):
        world.step(0.0, 0.0)
        beeps.append(decide_beep(rule, world, None))
    assert not beeps[0] and any(beeps)  # beeps once it is within 1 m, not before


def test_results_do_not_depend_on_the_number_of_workers():
    serial = list(evaluate("circular", 6, 10, SHORT, ExpertPolicy, "fd:1.0", workers=1))
    parallel = list(evaluate("circular", 6, 10, SHORT, ExpertPolicy, "fd:1.0", workers=2))
    assert serial == parallel
    assert [r.seed for r in serial] == list(range(10, 16))


def test_results_json_and_atomic_write(tmp_path):
    records = [run_episode("circular", s, SHORT, ExpertPolicy(), "none") for s in (0, 1)]
    doc = results_json(records, {"scenario": "circular"})
    assert set(doc) == {"aggregate", "episodes", "config"}
    assert [e["index"] for e in doc["episodes"]] == [0, 1]
    path = tmp_path / "out.json"
    write_json(path, doc)
    assert json.loads(path.read_text()) == doc
    with pytest.raises(ValueError, match="cannot write"):
        write_json(tmp_path / "no" / "out.json", doc)
    bad = dataclasses.replace(records[0], time=float("nan"))
    with pytest.raises(ValueError):
        write_json(tmp_path / "nan.json", results_json([bad], {}))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_beeping_makes_pedestrians_give_way():
    # A pedestrian stands in the way; beeping moves it, silence leaves the robot stuck behind.
    outcomes = {}
    for rule in ("none", "fd:1.0"):
        world = custom_world(
            (0.0, 0.0, 0.0),
            (3.0, 0.0),
            ped_pos=[(1.5, 0.0)],
            params=dataclasses.replace(SHORT, max_steps=80),
        )
        outcomes[rule] = run_world(world, ExpertPolicy(), rule)
    assert outcomes["fd:1.0"].outcome == "success"
    assert outcomes["fd:1.0"].beep_steps > 0
    assert outcomes["none"].beep_steps == 0
    assert outcomes["fd:1.0"].time < outcomes["none"].time or outcomes["none"].outcome != "success"
    assert np.isfinite(outcomes["none"].path_length)


class ScriptedBeepPlanner:
    """Stands still and reports the next beep probability of `probs` (then 0) each step."""

    def __init__(self, probs):
        self.probs = list(probs)

    def __call__(self, world):
        return 0.0, 0.0, self.probs.pop(0) if self.probs else 0.0


def _beeping_steps(probs, steps=20, **settings):
    world = custom_world(
        (0.0, 0.0, 0.0),
        (9.0, 0.0),
        ped_pos=[(3.0, 3.0)],
        params=dataclasses.replace(SHORT, max_steps=steps),
    )
    episode = Episode(world, "sli", BeepSettings(**settings))
    planner = ScriptedBeepPlanner(probs)
    sounding = []
    while not episode.done:
        sounding.append(episode.step(*planner(world)))
    return sounding


def test_one_request_sounds_for_the_beep_duration():
    assert _beeping_steps([0.7]) == [True] * 5 + [False] * 15
    assert _beeping_steps([0.7], duration_s=0.2) == [True] * 2 + [False] * 18


def test_a_sustained_request_beeps_without_gaps_and_the_interval_spaces_them():
    assert all(_beeping_steps([0.7] * 20))
    # 1 s between beep starts and 0.5 s beeps: half of the time silent.
    assert _beeping_steps([0.7] * 20, interval_s=1.0) == ([True] * 5 + [False] * 5) * 2


def test_hysteresis_keeps_a_hovering_probability_beeping():
    # 0.45 is under the threshold but above threshold − hysteresis: the request stays on.
    assert all(_beeping_steps([0.7] + [0.45] * 19))
    assert not any(_beeping_steps([0.45] * 20))
    # Without hysteresis, the request ends with the first step under the threshold.
    assert _beeping_steps([0.7] + [0.45] * 19, hysteresis=0.0)[5:] == [False] * 15


def test_bad_beep_settings_are_refused():
    for bad in ({"duration_s": 0.0}, {"interval_s": math.nan}, {"threshold": 0.05}):
        with pytest.raises(ValueError):
            BeepSettings(**bad)
