"""`sli-train all`'s overrides reach the pipeline's configuration, and only those."""

from __future__ import annotations

import pytest

from sli.train import cli, pipeline
from sli.train.pipeline import PipelineConfig


@pytest.fixture
def configs(monkeypatch):
    seen: list[PipelineConfig] = []

    def record(out, config, command):
        seen.append(config)
        return {"stages": {}}

    monkeypatch.setattr(pipeline, "run_pipeline", record)
    return seen


def test_the_defaults_reach_the_pipeline_unchanged(tmp_path, configs):
    assert cli.main(["all", "--out", str(tmp_path / "run")]) == 0
    assert configs[0].ppo == PipelineConfig().ppo
    config = configs[0]
    assert (config.collect_episodes, config.dagger_rounds, config.sli_dagger_rounds) == (
        PipelineConfig().collect_episodes,
        PipelineConfig().dagger_rounds,
        0,
    )
    assert config.start is None and config.oracle == PipelineConfig().oracle


def test_imitation_sizes_reach_the_config(tmp_path, configs):
    argv = ["all", "--out", str(tmp_path / "run"), "--collect-episodes", "50"]
    more = ["--dagger-rounds", "3", "--sli-dagger-rounds", "2", "--oracle-wait-steps", "5"]
    assert cli.main([*argv, *more, "--sl-samples", "20000"]) == 0
    assert configs[0].sl_samples == 20_000
    assert (configs[0].collect_episodes, configs[0].dagger_rounds) == (50, 3)
    assert (configs[0].sli_dagger_rounds, configs[0].oracle.wait_steps) == (2, 5)
    assert configs[0].oracle.horizon_steps == PipelineConfig().oracle.horizon_steps
    assert configs[0].dagger_episodes == PipelineConfig().dagger_episodes


def test_silent_every_expert_coef_and_iterations_reach_the_ppo_config(tmp_path, configs):
    argv = ["all", "--out", str(tmp_path / "run"), "--ppo-iterations", "7"]
    assert cli.main([*argv, "--ppo-silent-every", "0", "--ppo-expert-coef", "2.5"]) == 0
    ppo = configs[0].ppo
    assert (ppo.iterations, ppo.env.silent_every, ppo.expert_coef) == (7, 0, 2.5)
    assert ppo.env.scenarios == PipelineConfig().ppo.env.scenarios
