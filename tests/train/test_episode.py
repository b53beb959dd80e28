"""The one episode runner: it steps a world as the robot's beep decision and the world's own
control step do, and the loops built on it (sli-eval, PPO's environments) play the same
episode from the same seed."""

import dataclasses

import numpy as np

from sli.runtime.interaction import parse_interaction
from sli.sim.metrics import EpisodeMeter
from sli.sim.params import SimParams
from sli.sim.scenarios import make_world
from sli.train.envs import Env, EnvConfig
from sli.train.episode import Episode, SimBeeper
from sli.train.evaluate import ExpertPolicy, run_world

SHORT = SimParams(max_steps=60)


def _same_state(a, b) -> bool:
    return (
        a.t == b.t
        and a.beep_until == b.beep_until
        and a.outcome == b.outcome
        and np.array_equal(a.robot, b.robot)
        and np.array_equal(a.ped_pos, b.ped_pos)
        and np.array_equal(a.odom, b.odom)
    )


class ScriptedPlanner:
    """The expert's command with a beep probability drawn from a fixed generator."""

    def __init__(self, seed: int):
        self.expert = ExpertPolicy()
        self.rng = np.random.default_rng(seed)

    def __call__(self, world):
        v, omega, _ = self.expert(world)
        return v, omega, float(self.rng.random())


def test_an_episode_steps_as_the_beeper_and_the_world_do():
    for rule in ("sli", "fd:1.0", "none"):
        world, reference = make_world("random", 3, SHORT), make_world("random", 3, SHORT)
        episode = Episode(world, rule)
        beeper, meter = SimBeeper(parse_interaction(rule)), EpisodeMeter(reference)
        planner, reference_planner = ScriptedPlanner(1), ScriptedPlanner(1)
        while not reference.done:
            v, omega, prob = reference_planner(reference)
            beeping = beeper.step(reference, prob)
            reference.step(v, omega)
            meter.after_step(reference, beeping)
            assert episode.step(*planner(world)) == beeping
            assert _same_state(world, reference)
        assert episode.done and episode.record() == meter.record(reference)
        assert (episode.meter.beep_steps > 0) == (rule != "none")


def test_a_beep_the_caller_decides_sounds_for_that_step_only():
    world, reference = make_world("circular", 4, SHORT), make_world("circular", 4, SHORT)
    episode = Episode(world, "fd:5.0")  # the rule would beep: the caller's word wins
    pattern = [True, False, False, True, True] + [False] * 10
    for beep in pattern:
        assert episode.step(0.3, 0.1, beep=beep) == beep
        reference.step(0.3, 0.1, beep)
        assert _same_state(world, reference)
    assert episode.meter.steps == len(pattern) and episode.meter.beep_steps == sum(pattern)


def _ppo_episode(config: EnvConfig) -> dict:
    """The summary of a PPO environment's first episode (seed `seed_base`) under the planner."""
    env, planner = Env(config, 0, 1), ScriptedPlanner(2)
    while True:
        _, info = env.step(*planner(env.world))
        if info is not None:
            return info


def test_sli_eval_and_a_ppo_environment_play_the_same_episode():
    config = EnvConfig(scenarios=("random",), params=SHORT, seed_base=7_000, silent_every=0)
    info = _ppo_episode(config)
    record = run_world(make_world("random", 7_000, SHORT), ScriptedPlanner(2), "sli")
    assert (info["outcome"], info["steps"], info["beeps"]) == (
        record.outcome,
        record.steps,
        record.beep_steps,
    )
    assert record.beep_steps > 0
    # Another beep threshold changes the episode: the comparison above is not vacuous.
    other = dataclasses.replace(config, beep=dataclasses.replace(config.beep, threshold=0.95))
    assert _ppo_episode(other)["beeps"] != info["beeps"]
