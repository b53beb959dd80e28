"""PPO on a trivially easy scenario (no pedestrians, goal 1 m straight ahead, 2.5 s to get
there) turns a fresh planner that drives too slowly into one that arrives; resuming continues
from the saved state; rollouts over worker processes match in-process ones and sample the
actions that `Normal.sample()` would; the rollout graph follows the networks' training."""

from __future__ import annotations

import csv
import dataclasses

import numpy as np
import pytest
import torch

from sli.models import build_networks, load_checkpoint, make_provenance, save_checkpoint
from sli.sim.expert import ExpertPlanner
from sli.sim.geometry import Obstacles
from sli.sim.params import SimParams
from sli.sim.scenarios import custom_world
from sli.train.critic import TimedCritic
from sli.train.envs import Env, EnvConfig, EnvGroup, VecEnv
from sli.train.episode import Episode
from sli.train.imitation import imitation_error
from sli.train.ppo import PPOConfig, train_ppo
from sli.train.rollout import INPUTS, OUTPUTS, collect
from sli.train.rollout_export import RolloutGraphs

EASY = dataclasses.replace(
    SimParams(),
    n_pedestrians=0,
    circle_radius_min=0.5,
    circle_radius_max=0.5,
    robot_yaw_jitter=0.0,
    max_steps=25,
    laser_noise=0.0,
)
EASY_ENV = EnvConfig(scenarios=("circular",), params=EASY)


def success_rate(planner, episodes: int = 6) -> float:
    """Deterministic (mean action) success over fresh evaluation seeds."""
    config = dataclasses.replace(EASY_ENV, seed_base=7_000)
    wins = 0
    for i in range(episodes):
        env = Env(config, i, episodes)
        while True:
            o = env.observe()
            s, p, g = (torch.from_numpy(a) for a in (o.sensor_map, o.ped_map, o.goal))
            with torch.no_grad():
                v, w = planner.action_mean(s, p, g)[0].tolist()
            _, info = env.step(v, w, 0.0)
            if info is not None:
                wins += info["outcome"] == "success"
                break
    return wins / episodes


def test_an_environment_refuses_seeds_past_its_range():
    config = dataclasses.replace(EASY_ENV, seed_base=7_000, seed_end=7_004)
    assert Env(config, 1, 2, start=1).world is not None  # seed 7,003, the last in range
    with pytest.raises(RuntimeError, match=r"used up its episode seeds 7000\.\.7003"):
        Env(config, 1, 2, start=2)  # seed 7,005
    with pytest.raises(ValueError, match="must be above seed_base"):
        EnvConfig(seed_base=7_000, seed_end=7_000)


def _beeps_of_one_step(config: EnvConfig, index: int, ped_xy: tuple[float, float]) -> int:
    env = Env(config, index, 4)
    world = custom_world((0.0, 0.0, 0.0), (0.0, 0.0), ped_pos=[ped_xy], params=EASY)
    env.runner = Episode(world, env.interaction, config.beep)
    _, info = env.step(0.0, 0.0, 0.9)  # the goal under the robot: the episode ends at once
    assert info is not None
    return info["beeps"]


def test_an_environment_beeps_as_the_robot_does():
    far, near = (1.2, 0.0), (0.9, 0.0)
    # Plain SLI: the model's request alone; sli:D's reach rule when configured.
    assert _beeps_of_one_step(EASY_ENV, 1, far) == 1
    gated = dataclasses.replace(EASY_ENV, sli_reach=1.0)
    assert _beeps_of_one_step(gated, 1, far) == 0
    assert _beeps_of_one_step(gated, 1, near) == 1
    # Every fourth environment never beeps: there nobody is asked to yield.
    assert _beeps_of_one_step(EASY_ENV, 0, near) == 0
    assert _beeps_of_one_step(EASY_ENV, 4, near) == 0


def _reward_of_standing_still(obstacles: Obstacles | None) -> float:
    env = Env(EASY_ENV, 1, 2)
    world = custom_world((0.0, 0.0, 0.0), (3.0, 0.0), obstacles=obstacles, params=EASY)
    env.runner = Episode(world, env.interaction, EASY_ENV.beep)
    env.goal_distance = 3.0
    reward, info = env.step(0.0, 0.0, 0.0)
    assert info is None
    return reward


def test_standing_close_to_an_obstacle_costs():
    r = EASY_ENV.reward
    assert _reward_of_standing_still(None) == pytest.approx(r.step)
    # a pillar whose surface is 0.1 m from the robot's body, beside it
    pillar_at = EASY.robot_radius + 0.1 + 0.2
    near = _reward_of_standing_still(Obstacles(circles=[[0.0, pillar_at, 0.2]]))
    assert near == pytest.approx(r.step - r.obs_near_weight * (r.obs_near_distance - 0.1))
    far = _reward_of_standing_still(Obstacles(circles=[[0.0, pillar_at + 0.5, 0.2]]))
    assert far == pytest.approx(r.step)


def test_running_out_of_steps_costs_the_timeout():
    r = EASY_ENV.reward
    env = Env(EASY_ENV, 1, 2)
    last = dataclasses.replace(EASY, max_steps=1)
    env.runner = Episode(custom_world((0.0, 0.0, 0.0), (3.0, 0.0), params=last), env.interaction)
    env.goal_distance = 3.0
    assert env.time_left == 1.0
    reward, info = env.step(0.0, 0.0, 0.0)
    assert info is not None and info["outcome"] == "timeout"
    assert reward == pytest.approx(r.step + r.timeout)


def test_the_critic_starts_as_the_planners_own_value_whatever_the_time():
    planner = build_networks("compact", 4)[0].eval()
    critic = TimedCritic.from_planner(planner).eval()
    obs = (torch.rand(3, 1, 48, 48), torch.rand(3, 3, 48, 48), torch.rand(3, 5))
    with torch.no_grad():
        own = planner(*obs)[1]
        for left in (0.0, 0.3, 1.0):
            torch.testing.assert_close(critic(*obs, torch.full((3,), left)), own)


def test_ppo_learns_the_easy_scenario_and_resumes(tmp_path):
    torch.manual_seed(0)
    planner, interaction = build_networks("compact", 3)
    with torch.no_grad():  # start too slow: mean v ≈ 0.24 m/s cannot cover 0.7 m in 2.5 s
        planner.mean_head.bias.copy_(torch.tensor([-0.4, 0.0]))
    assert success_rate(planner) == 0.0
    init = tmp_path / "init.pt"
    save_checkpoint(init, planner, interaction, make_provenance("test", 0))
    (tmp_path / "ckpt").mkdir()
    config = PPOConfig(
        iterations=4,
        n_envs=4,
        n_steps=50,
        epochs=3,
        minibatch=50,
        actor_lr=5e-3,
        value_warmup=0,
        init_std=(0.15, 0.1),
        env=EASY_ENV,
    )
    result = train_ppo(init, tmp_path, config, seed=0, workers=0, command="test")
    assert result["iterations"] == 4
    # resume: four more iterations on top of the saved state
    more = dataclasses.replace(config, iterations=8)
    result = train_ppo(init, tmp_path, more, seed=0, workers=0, command="test")
    assert result["iterations"] == 8 and result["env_steps"] == 8 * 4 * 50
    with open(tmp_path / "ppo_log.csv") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["iteration"]) for r in rows] == list(range(1, 9))
    assert (tmp_path / "curves.png").stat().st_size > 0
    trained = load_checkpoint(tmp_path / "ckpt/ppo.pt").planner
    assert success_rate(trained) >= 0.5


@pytest.mark.parametrize("critic", [False, True])
def test_a_ppo_state_of_an_older_critic_is_refused_in_one_line(tmp_path, critic):
    planner, interaction = build_networks("compact", 3)
    init = tmp_path / "init.pt"
    save_checkpoint(init, planner, interaction, make_provenance("test", 0))
    (tmp_path / "ckpt").mkdir()
    state = tmp_path / "ckpt/ppo_state.pt"
    older = {"planner": planner.state_dict(), "iteration": 3}  # no critic of its own
    if critic:  # a critic without the time input
        older["critic"] = planner.state_dict()
    torch.save(older, state)
    with pytest.raises(SystemExit) as refused:
        train_ppo(init, tmp_path, PPOConfig.smoke(), seed=0, workers=0, command="test")
    assert str(refused.value) == f"{state}: its critic did not see the time left; delete it"
    assert not (tmp_path / "ckpt/ppo.pt").exists() and not (tmp_path / "ppo_log.csv").exists()


def test_rollout_actions_are_what_normal_sample_draws():
    mean, std = torch.rand(4, 2), torch.tensor([0.1, 0.3])
    torch.manual_seed(3)
    sampled = torch.distributions.Normal(mean, std.expand_as(mean)).sample()
    torch.manual_seed(3)
    assert torch.equal(torch.randn(4, 2) * std.expand_as(mean) + mean, sampled)


def test_rollouts_over_workers_match_in_process_rollouts():
    config = dataclasses.replace(EASY_ENV, params=dataclasses.replace(EASY, n_pedestrians=2))
    planner, interaction = build_networks("compact", 1)
    critic = TimedCritic.from_planner(build_networks("compact", 2)[0])
    with torch.no_grad():  # let the time left matter
        critic.net.fc2.weight[:, -1].normal_(0.0, 1.0, generator=torch.Generator().manual_seed(5))
    noise = torch.randn(12, 4, 2, generator=torch.Generator().manual_seed(4))
    graph = RolloutGraphs(planner, critic, interaction).current()
    results = []
    for workers in (0, 2):
        envs = VecEnv(config, 4, workers)
        try:
            results.append([envs.rollout(graph, noise[k : k + 6].numpy()) for k in (0, 6)])
            assert envs.episodes == results[-1][-1].episodes
        finally:
            envs.close()
    for local, remote in zip(*results, strict=True):
        assert np.array_equal(local.sensor[0], remote.sensor[0])
        assert np.array_equal(local.done, remote.done)
        assert [f[:2] for f in local.finished] == [f[:2] for f in remote.finished]
        for name in ("sensor", "ped", "goal", "action", "logp", "value", "time_left", "reward"):
            # batches of 4 and of 2 may round the last bit differently
            np.testing.assert_allclose(getattr(local, name), getattr(remote, name), atol=1e-4)
    first = results[0][0]
    assert first.finished, "the easy episodes end within 12 steps"
    assert first.value.shape == (7, 4) and first.sensor.shape == (6, 4, 1, 48, 48)
    # the second rollout starts where the first left off, not from a fresh observation
    assert not np.array_equal(results[0][1].sensor[0], first.sensor[0])
    # step 0 of the first rollout: the planner's mean moved by its std times the noise
    # and the critic, not the planner's own value head, valued the state and its time left
    assert np.array_equal(first.time_left[0], np.ones(4, np.float32))
    assert first.time_left[1] == pytest.approx([1.0 - 1.0 / EASY.max_steps] * 4)
    obs = [torch.from_numpy(a[0]) for a in (first.sensor, first.ped, first.goal)]
    with torch.no_grad():
        mean, own_value = planner(*obs)
        expected = noise[0] * planner.log_std.exp() + mean
        value = critic(*obs, torch.from_numpy(first.time_left[0]))
        later = critic(*obs, torch.full((4,), 0.5))
    np.testing.assert_allclose(first.action[0], expected.numpy(), atol=1e-5)
    np.testing.assert_allclose(first.value[0], value.numpy(), atol=1e-5)
    assert not np.allclose(first.value[0], own_value.numpy(), atol=1e-3)
    assert not np.allclose(first.value[0], later.numpy(), atol=1e-3)


def test_a_group_renders_each_observation_once():
    group = EnvGroup(EASY_ENV, [0, 1], 2, [0, 0])
    planner, interaction = build_networks("compact", 1)
    graph = RolloutGraphs(planner, TimedCritic.from_planner(planner), interaction).current()
    first = collect(group, graph, np.zeros((3, 2, 2), np.float32), False)
    kept = tuple(a.copy() for a in group.next_obs)
    second = collect(group, graph, np.zeros((1, 2, 2), np.float32), False)
    for a, b in zip(kept, (second.sensor[0], second.ped[0], second.goal[0]), strict=True):
        assert np.array_equal(a, b)
    assert first.reward.shape == (3, 2)
    assert np.isnan(first.expert).all()  # nobody asked the expert


def test_the_rollout_graph_follows_the_trained_weights():
    planner, interaction = build_networks("compact", 1)
    critic = TimedCritic.from_planner(planner)
    graphs = RolloutGraphs(planner, critic, interaction)
    before = graphs.current()
    with torch.no_grad():  # what an update does: every weight of the planner and critic moves
        for p in (*planner.parameters(), *critic.parameters()):
            p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())))
    after = graphs.current()
    assert after.digest != before.digest
    generator = torch.Generator().manual_seed(6)
    inputs = (
        (torch.rand(3, 1, 48, 48, generator=generator) < 0.2).float(),
        torch.rand(3, 3, 48, 48, generator=generator),
        torch.rand(3, 5, generator=generator),
        torch.rand(3, generator=generator),
        torch.randn(3, 2, generator=generator),
    )
    feed = dict(zip(INPUTS, (a.numpy() for a in inputs), strict=True))
    got = after.session().run(None, feed)
    stale = before.session().run(None, feed)
    with torch.no_grad():
        mean = planner.action_mean(*inputs[:3])
        std = planner.log_std.exp().expand_as(mean)
        action = inputs[4] * std + mean
        command = torch.max(torch.min(action, planner.action_high), planner.action_low)
        expected = (
            action,
            command,
            torch.distributions.Normal(mean, std).log_prob(action).sum(-1),
            critic(*inputs[:4]),
            interaction.beep_probability(inputs[1], command)[:, 0],
        )
    for name, g, s, e in zip(OUTPUTS, got, stale, expected, strict=True):
        np.testing.assert_allclose(g, e.numpy(), atol=1e-5, err_msg=name)
        if name in ("action", "command", "value"):  # what the moved weights compute
            assert not np.allclose(s, e.numpy(), atol=1e-3), name


def test_a_rollout_asked_for_it_holds_the_experts_command_in_each_state():
    config = dataclasses.replace(EASY_ENV, params=dataclasses.replace(EASY, n_pedestrians=3))
    planner, interaction = build_networks("compact", 1)
    graph = RolloutGraphs(planner, TimedCritic.from_planner(planner), interaction).current()
    group = EnvGroup(config, [0], 1, [0])
    twin = Env(config, 0, 1)  # the same world, driven below by the rollout's own commands
    r = collect(group, graph, np.zeros((3, 1, 2), np.float32), True)
    expert = ExpertPlanner()
    low, high = planner.action_low.numpy(), planner.action_high.numpy()
    for t in range(3):
        np.testing.assert_allclose(r.expert[t, 0], expert.act(twin.world), atol=1e-6)
        twin.step(*np.clip(r.action[t, 0], low, high).tolist(), 0.0)


def test_the_expert_term_pulls_ppo_towards_the_expert(tmp_path):
    env = EASY_ENV
    planner, interaction = build_networks("compact", 3)
    init = tmp_path / "init.pt"
    save_checkpoint(init, planner, interaction, make_provenance("test", 0))
    # States of fresh episodes, labelled by the expert: what the trained planners are held to.
    graph = RolloutGraphs(planner, TimedCritic.from_planner(planner), interaction).current()
    probe = VecEnv(dataclasses.replace(env, seed_base=7_000), 2, 0)
    states = probe.rollout(graph, np.zeros((60, 2, 2), np.float32), expert=True)
    obs = [torch.from_numpy(a.reshape(120, *a.shape[2:])) for a in (states.sensor, states.ped)]
    goal, expert = (torch.from_numpy(a.reshape(120, -1)) for a in (states.goal, states.expert))
    errors = {}
    for coef in (0.0, 50.0):
        out = tmp_path / f"coef{coef:g}"
        (out / "ckpt").mkdir(parents=True)
        config = PPOConfig(
            iterations=4, n_envs=2, n_steps=40, epochs=4, minibatch=10, actor_lr=1e-2,
            value_warmup=0, expert_coef=coef, env=env,
        )  # fmt: skip
        torch.manual_seed(0)
        train_ppo(init, out, config, seed=0, workers=0, command="test")
        trained = load_checkpoint(out / "ckpt/ppo.pt").planner
        with torch.no_grad():
            errors[coef] = imitation_error(trained, trained.action_mean(*obs, goal), expert).item()
        with open(out / "ppo_log.csv") as f:
            logged = [r["expert_loss"] for r in csv.DictReader(f)]
        assert all((x == "nan") == (coef == 0) for x in logged)
    assert errors[50.0] < 0.5 * errors[0.0]
