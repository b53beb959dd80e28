"""Episode records and Table II aggregates on scripted episodes with known outcomes."""

import math

import pytest

from sli.sim.geometry import Obstacles
from sli.sim.metrics import AGGREGATE_KEYS, EpisodeMeter, EpisodeRecord, aggregate, format_table
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world


def _run(world, v, omega=0.0, beep_on=()):
    meter = EpisodeMeter(world)
    k = 0
    while not world.done:
        beep = k in beep_on
        world.step(v, omega, beep)
        meter.after_step(world, beep)
        k += 1
    return meter.record(world)


def test_scripted_success_record():
    world = custom_world((0.0, 0.0, 0.0), (3.0, 0.0), ped_pos=[(1.5, 2.0)])
    record = _run(world, 0.6, beep_on={0, 1, 5})
    assert record.outcome == "success"
    assert record.beep_steps == 3
    assert record.steps == math.ceil(record.time / 0.1 - 1e-9)
    assert record.path_length == pytest.approx(2.7, abs=0.07)
    assert record.min_ped_distance == pytest.approx(2.0, abs=0.01)  # passing under it


def test_scripted_records_of_every_outcome():
    params = SimParams(max_steps=40, ped_sees_robot=False)
    box = Obstacles(boxes=[[1.5, 0.0, 0.2, 1.0, 0.0]])
    records = [
        _run(custom_world((0.0, 0.0, 0.0), (2.0, 0.0), params=params), 0.6),
        _run(custom_world((0.0, 0.0, 0.0), (3.0, 0.0), params=params, obstacles=box), 0.6),
        _run(
            custom_world(
                (0.0, 0.0, 0.0),
                (3.0, 0.0),
                ped_pos=[(0.0, 2.0)],
                ped_goals=[(0.0, -2.0)],
                params=params,
            ),
            0.0,
        ),
        _run(custom_world((0.0, 0.0, 0.0), (3.0, 0.0), params=params), 0.0, beep_on={1, 2}),
    ]
    outcomes = [r.outcome for r in records]
    assert outcomes == ["success", "obs_collision", "ped_collision", "timeout"]
    assert records[3].steps == 40 and records[3].time == pytest.approx(4.0)
    assert records[3].min_ped_distance is None  # no pedestrians in that world
    agg = aggregate(records)
    assert tuple(agg) == AGGREGATE_KEYS
    assert agg["episodes"] == 4
    for key in ("success", "ped_collision", "obs_collision", "timeout"):
        assert agg[key] == 0.25
    steps = sum(r.steps for r in records)
    assert agg["beep"] == pytest.approx(2 / steps)
    assert agg["mean_time"] == pytest.approx(records[0].time)


def test_aggregate_of_known_records_and_table():
    def rec(outcome, time, steps, beeps):
        return EpisodeRecord("random", 0, outcome, time, steps, beeps, 1.0, 2.0)

    records = [rec("success", 10.0, 100, 10), rec("success", 20.0, 200, 0)]
    records += [rec("ped_collision", 3.0, 30, 30), rec("timeout", 20.0, 200, 0)]
    agg = aggregate(records)
    assert agg["success"] == 0.5 and agg["ped_collision"] == 0.25 and agg["timeout"] == 0.25
    assert agg["beep"] == pytest.approx(40 / 530)
    assert agg["mean_time"] == pytest.approx(15.0)
    base = aggregate(records[3:])
    table = format_table([("random", "model", "FD(1)", agg), ("random", "expert", "Base", base)])
    lines = table.splitlines()
    assert lines[0].split() == [
        "Scenario",
        "Planner",
        "Method",
        "Episodes",
        "Success",
        "PedColl",
        "ObsColl",
        "Timeout",
        "Beep",
        "MeanTime",
    ]
    rates = ["0.500", "0.250", "0.000", "0.250", "0.075"]
    assert lines[2].split() == ["random", "model", "FD(1)", "4", *rates, "15.00s"]
    assert lines[3].split()[-2:] == ["0.000", "-"]  # Base never beeps; no success, no time
    with pytest.raises(ValueError):
        aggregate([])


def test_record_needs_a_finished_episode():
    world = custom_world((0.0, 0.0, 0.0), (3.0, 0.0))
    with pytest.raises(ValueError, match="not finished"):
        EpisodeMeter(world).record(world)
