"""A tiny end-to-end training run: expert episodes with oracle labels, behaviour cloning and the
SLI module; the losses go down. Also the data plumbing it rests on."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from sli.models import BEEP_CLASS, build_networks
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.sim.world import World
from sli.spec import BEEP_DURATION_S
from sli.train import collect as collect_module
from sli.train.batches import mirror_action, mirror_goal, mirror_maps
from sli.train.collect import CollectConfig, collect, run_collect_episode
from sli.train.imitation import BCConfig, PlannerDriver, train_bc
from sli.train.simobs import SimObserver, decode_sensor_map, encode_sensor_map
from sli.train.sl import (
    SLConfig,
    beep_probabilities,
    binary_metrics,
    calibrate,
    split_by_episode,
    train_sli,
)

SHORT = dataclasses.replace(SimParams(), max_steps=40)


@pytest.fixture(scope="module")
def tiny_data():
    config = CollectConfig(params=SHORT, sli_prob=1.0, bc_stride=1)
    jobs = [("random", 1_000_000), ("circular", 1_000_000), ("circular", 1_000_001)]
    return collect(jobs, config, workers=2)


def test_observer_matches_the_runtime_builder_and_codes_are_lossless():
    world = make_world("circular", 3, SHORT)
    obs = SimObserver().observe(world)
    assert obs.sensor_map.shape == (1, 1, 48, 48) and obs.ped_map.shape == (1, 3, 48, 48)
    assert np.array_equal(decode_sensor_map(encode_sensor_map(obs.sensor_map)), obs.sensor_map)
    # the goal vector holds the goal in the robot frame: distance preserved
    gx, gy = obs.goal[0, :2]
    assert np.hypot(gx, gy) == pytest.approx(np.hypot(*(world.goal[:2] - world.robot[:2])), 1e-5)


def test_collection_is_deterministic_per_seed(tiny_data):
    bc, sli, outcomes = tiny_data
    again_bc, again_sli, _ = run_collect_episode(
        "circular", 1_000_001, CollectConfig(params=SHORT, sli_prob=1.0, bc_stride=1)
    )
    rows = bc["seed"] == 1_000_001
    assert np.array_equal(bc["action"][rows & (bc["scenario"] == 1)], again_bc["action"])
    sli_rows = (sli["seed"] == 1_000_001) & (sli["scenario"] == 1)
    assert np.array_equal(sli["label"][sli_rows], again_sli["label"])
    assert np.array_equal(sli["ped_map"][sli_rows], again_sli["ped_map"])
    assert len(outcomes) == 3 and len(sli["label"]) == len(bc["action"])
    assert set(np.unique(sli["label"])) <= {0, 1}


def test_mirror_is_an_involution_and_flips_sides():
    maps = torch.randn(2, 3, 48, 48)
    assert torch.equal(mirror_maps(mirror_maps(maps, 2), 2), maps)
    m = mirror_maps(maps, 2)
    assert torch.equal(m[:, 0, :, 0], maps[:, 0, :, -1]) and torch.equal(
        m[:, 2], -maps[:, 2].flip(-1)
    )
    goal = torch.tensor([[1.0, 2.0, 0.5, 0.3, -0.2]])
    assert torch.equal(mirror_goal(goal), torch.tensor([[1.0, -2.0, -0.5, 0.3, 0.2]]))
    assert torch.equal(mirror_action(torch.tensor([[0.4, 0.7]])), torch.tensor([[0.4, -0.7]]))


def test_behaviour_cloning_lowers_the_loss(tiny_data):
    bc, _, _ = tiny_data
    planner, _ = build_networks("compact", 0)
    torch.manual_seed(0)
    losses = train_bc(planner, bc, BCConfig(epochs=4, batch_size=32, lr=1e-3), seed=0)
    assert losses[-1] < 0.7 * losses[0]


def test_sli_training_lowers_the_loss(tiny_data):
    _, sli, _ = tiny_data
    labels = dict(sli)
    # The tiny set has few or no beeps: make a learnable rule (beep when moving fast) so the
    # loss has something to go down on.
    labels["label"] = (labels["command"][:, 0] > 0.3).astype(np.int8)
    _, net = build_networks("compact", 0)
    torch.manual_seed(0)
    losses = train_sli(net, labels, SLConfig(epochs=15, batch_size=64, lr=5e-3), seed=0)
    assert losses[-1] < 0.6 * losses[0]


def test_split_by_episode_keeps_episodes_whole(tiny_data):
    _, sli, _ = tiny_data
    train, test = split_by_episode(sli, 0.34, seed=0)
    key = lambda c: set(zip(c["scenario"].tolist(), c["seed"].tolist(), strict=True))  # noqa: E731
    assert key(train).isdisjoint(key(test)) and len(key(test)) == 1
    assert len(train["label"]) + len(test["label"]) == len(sli["label"])


def test_binary_metrics():
    m = binary_metrics(np.array([1, 1, 0, 0, 1]), np.array([1, 0, 0, 1, 1]))
    assert m["accuracy"] == pytest.approx(0.6)
    assert m["precision"] == pytest.approx(2 / 3) and m["recall"] == pytest.approx(2 / 3)
    assert m["f1"] == pytest.approx(2 / 3)


def net_beeping_by_speed(probabilities: np.ndarray):
    """An SLI net whose P(beep) is sigmoid(10 v - 5), and validation rows (blank pedestrian
    maps) whose commands give it exactly `probabilities`."""
    _, net = build_networks("compact", 0)
    with torch.no_grad():
        for param in net.parameters():
            param.zero_()
        net.fc.weight[0, -2] = 1.0  # the command's v
        net.out.weight[BEEP_CLASS, 0] = 10.0
        net.out.bias[BEEP_CLASS] = -5.0
    v = (np.log(probabilities / (1 - probabilities)) + 5.0) / 10.0
    n = len(v)
    rows = {
        "ped_map": np.zeros((n, 3, 48, 48), np.float16),
        "command": np.stack([v, np.zeros(n)], 1).astype(np.float32),
    }
    return net, rows


def test_calibration_keeps_the_recall_target_and_folds_the_threshold():
    beeps = np.array([0.12, 0.33, 0.47, 0.62, 0.81, 0.9, 0.95, 0.97, 0.98, 0.99])
    quiet = np.array([0.02, 0.2, 0.4, 0.6])
    p = np.concatenate([beeps, quiet])
    for target, expected in ((0.9, 0.30), (0.8, 0.45), (1.0, 0.10)):
        net, rows = net_beeping_by_speed(p)
        rows["label"] = np.array([1] * len(beeps) + [0] * len(quiet), np.int8)
        assert beep_probabilities(net, rows) == pytest.approx(p, abs=1e-5)
        assert calibrate(net, rows, target) == expected
        # folded: the exported 0.5 now means `expected`
        assert np.array_equal(beep_probabilities(net, rows) >= 0.5, p >= expected)


def test_calibration_without_validation_beeps_leaves_the_net_alone():
    net, rows = net_beeping_by_speed(np.array([0.3, 0.7]))
    rows["label"] = np.zeros(2, np.int8)
    before = net.out.bias.detach().clone()
    assert calibrate(net, rows, 0.9) == 0.5
    assert torch.equal(net.out.bias, before)


def test_collection_beeps_by_its_rule_and_the_rule_keeps_people_off_the_robot():
    def outcomes(beep: str) -> list[str]:
        config = CollectConfig(sli_prob=0.0, beep=beep)
        return [run_collect_episode("circular", 1_000_000 + s, config)[2] for s in range(6)]

    silent, beeping = outcomes("none"), outcomes("fd:1.0")
    # pedestrians do not see the robot: silent, it is walked into; FD(1.0) keeps them away
    assert silent.count("ped_collision") >= 1
    assert beeping.count("ped_collision") < silent.count("ped_collision")
    with pytest.raises(ValueError):
        run_collect_episode("random", 0, CollectConfig(beep="loud"))


def test_with_driver_beeps_the_drivers_sli_decides_every_beep_on_the_robots_path(monkeypatch):
    episode_worlds: list[World] = []
    starts: list[float] = []  # beeps started on the episode's world (not the oracle's copies)
    start_beep = World.start_beep

    def made(*args) -> World:
        episode_worlds.append(make_world(*args))
        return episode_worlds[-1]

    def counted(world: World, duration_s: float) -> None:
        if world is episode_worlds[-1]:
            starts.append(duration_s)
        start_beep(world, duration_s)

    monkeypatch.setattr(collect_module, "make_world", made)
    monkeypatch.setattr(World, "start_beep", counted)
    planner, sli = build_networks("compact", 0)
    config = CollectConfig(params=SHORT, sli_prob=1.0, bc_stride=10**9, driver_beeps=True)

    def run(beep_logit: float) -> tuple[int, int]:
        with torch.no_grad():
            sli.out.weight.zero_()
            sli.out.bias.zero_()
            sli.out.bias[BEEP_CLASS] = beep_logit
        starts.clear()
        drive = PlannerDriver(planner, sli)()
        _, labels, _ = run_collect_episode("random", 1_000_002, config, drive)
        return len(starts), int(labels["label"].sum())

    quiet_starts, quiet_beep_labels = run(-30.0)
    assert quiet_starts == 0 and quiet_beep_labels > 0  # the oracle labels, it does not beep
    loud_starts, _ = run(30.0)
    assert loud_starts > 0 and set(starts) == {BEEP_DURATION_S}  # the arbiter's beeps
    with pytest.raises(ValueError, match="driver"):
        run_collect_episode("circular", 1_000_000, config)
    with pytest.raises(ValueError, match="expert_prob"):
        CollectConfig(driver_beeps=True, expert_prob=0.2)
