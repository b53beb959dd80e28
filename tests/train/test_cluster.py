"""Ray as the backend of evaluation, data collection and PPO, on a real local Ray cluster (two
CPUs, loopback only): the same records and the same PPO iteration as the local worker
processes, a worker that dies is retried or reported, and a cluster that cannot be reached or a
missing Ray is one line and exit status 2."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import secrets
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from sli.models import build_networks, load_checkpoint, make_provenance, save_checkpoint
from sli.sim.params import SimParams
from sli.train.cluster import EXTRA, connect
from sli.train.collect import CollectConfig, collect, episode_jobs
from sli.train.envs import EnvConfig
from sli.train.evaluate import ExpertPolicy, evaluate
from sli.train.ppo import PPOConfig, train_ppo
from sli.train.processes import WorkerLost, Workers, start_group

FAST = ["--set", "max_steps=40"]
SHORT = SimParams(max_steps=40)
# Ray reads these when it starts: a token of this test run instead of one in the home folder,
# loopback addresses only, and no usage reports.
RAY_ENV = {
    "RAY_AUTH_TOKEN": secrets.token_hex(32),
    "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
    "RAY_USAGE_STATS_ENABLED": "0",
}


@pytest.fixture(scope="module")
def cluster() -> str:
    """A two-CPU Ray cluster started by `--ray local`'s own code; yields its address."""
    saved = {k: os.environ.get(k) for k in RAY_ENV}
    os.environ.update(RAY_ENV)
    import ray

    # Classes of this file travel to the Ray workers by value (workers cannot import tests/).
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        assert connect("local", 2) == 2
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def sli_eval(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "sli.train.eval_cli", *args],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, **RAY_ENV, **(env or {})},
    )


def test_sli_eval_on_ray_gives_the_json_of_the_local_pool(cluster, tmp_path):
    local, on_ray = tmp_path / "local.json", tmp_path / "ray.json"
    args = ["--interaction", "sli", "--scenario", "circular", "--episodes", "4", "--seed", "3"]
    args += [*FAST, "--workers", "2"]
    first = sli_eval(*args, "--json", str(local))
    assert first.returncode == 0, first.stderr
    second = sli_eval(*args, "--json", str(on_ray), "--ray", cluster)
    assert second.returncode == 0, second.stderr
    assert "4 episodes in" in second.stdout and f"2 worker(s) on Ray ({cluster})" in second.stdout
    assert "circular SLI 4/4 (100%)" in second.stderr  # progress counts the cluster's episodes
    a, b = json.loads(local.read_text()), json.loads(on_ray.read_text())
    assert [e["seed"] for e in b["episodes"]] == [3, 4, 5, 6]
    assert b["episodes"] == a["episodes"] and b["aggregate"] == a["aggregate"]
    assert (a["config"]["ray"], b["config"]["ray"]) == (None, cluster)
    assert {k: v for k, v in b["config"].items() if k != "ray"} == {
        k: v for k, v in a["config"].items() if k != "ray"
    }


def test_sli_eval_ray_auto_joins_the_cluster_of_ray_address(cluster, tmp_path):
    out = tmp_path / "auto.json"
    result = sli_eval(
        "--planner", "expert", "--interaction", "fd:1.0", "--episodes", "2", "--seed", "9",
        *FAST, "--json", str(out), "--ray", "auto", env={"RAY_ADDRESS": cluster},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    doc = json.loads(out.read_text())
    assert doc["config"]["ray"] == "auto" and doc["config"]["workers"] == 2  # the cluster's CPUs
    here = list(evaluate("random", 2, 9, SHORT, ExpertPolicy, "fd:1.0"))
    assert [e["outcome"] for e in doc["episodes"]] == [r.outcome for r in here]
    assert [e["steps"] for e in doc["episodes"]] == [r.steps for r in here]


class DiesOnce:
    """A planner factory whose first call, in whichever worker, kills that worker's process."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __call__(self) -> ExpertPolicy:
        try:
            os.close(os.open(self.marker, os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            return ExpertPolicy()
        os._exit(3)


def test_a_ray_worker_that_dies_is_retried_and_changes_nothing(cluster, tmp_path):
    marker = tmp_path / "died"
    workers = Workers(2, cluster)
    on_ray = list(evaluate("circular", 4, 20, SHORT, DiesOnce(marker), "fd:1.0", workers))
    assert marker.exists()  # one worker did die
    assert on_ray == list(evaluate("circular", 4, 20, SHORT, ExpertPolicy, "fd:1.0"))


def test_collection_on_ray_matches_the_local_pool(cluster):
    jobs = episode_jobs(("random", "circular"), 1, 1_000_000)
    config = CollectConfig(params=SHORT, sli_prob=0.5, beep="fd:1.0")
    local = collect(jobs, config, workers=1)
    on_ray = collect(jobs, config, workers=Workers(2, cluster))
    assert on_ray[2] == local[2]
    for a, b in zip(local[:2], on_ray[:2], strict=True):
        assert a.keys() == b.keys() and all((a[k] == b[k]).all() for k in a)


class Mortal:
    def pid(self) -> int:
        return os.getpid()

    def die(self) -> None:
        os._exit(3)


def test_a_dead_ray_actor_is_reported(cluster):
    group = start_group(Workers(2, cluster), Mortal, [(), ()])
    try:
        pids = group.call("pid", [(), ()])
        assert len(set(pids)) == 2 and os.getpid() not in pids
        with pytest.raises(WorkerLost, match="worker 0 was lost on the Ray cluster"):
            group.call("die", [(), ()])
    finally:
        group.close()


def _ppo_run(out: Path, init: Path, config: PPOConfig, workers) -> tuple[list[dict], dict]:
    (out / "ckpt").mkdir(parents=True)
    train_ppo(init, out, config, seed=0, workers=workers, command="test")
    with open(out / "ppo_log.csv") as f:
        timing = ("env_steps_per_s", "wall_s")
        rows = [{k: v for k, v in r.items() if k not in timing} for r in csv.DictReader(f)]
    return rows, load_checkpoint(out / "ckpt/ppo.pt").planner.state_dict()


def test_a_ppo_iteration_on_ray_actors_matches_the_local_one(cluster, tmp_path):
    planner, interaction = build_networks("compact", 3)
    init = tmp_path / "init.pt"
    save_checkpoint(init, planner, interaction, make_provenance("test", 0))
    params = dataclasses.replace(SHORT, n_pedestrians=2, max_steps=8)
    env = EnvConfig(scenarios=("circular", "random"), params=params)
    config = PPOConfig(
        iterations=1, n_envs=4, n_steps=12, epochs=1, minibatch=24, value_warmup=0, env=env
    )
    # Two local workers against two actors: the same groups batch the same observations, so
    # the rollouts agree to the last bit (another split may round the last bit differently).
    local_rows, local_weights = _ppo_run(tmp_path / "local", init, config, 2)
    ray_rows, ray_weights = _ppo_run(tmp_path / "ray", init, config, Workers(2, cluster))
    assert int(local_rows[0]["episodes"]) > 0  # episodes ended and restarted inside the actors
    assert ray_rows == local_rows
    assert all(torch.equal(local_weights[k], ray_weights[k]) for k in local_weights)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_address_is_one_line_and_exit_2(tmp_path):
    address = f"127.0.0.1:{_closed_port()}"
    result = sli_eval("--planner", "expert", "--episodes", "1", "--ray", address)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"sli-eval: error: --ray {address}: cannot reach a Ray head there (Connection refused)"
    ]
    out = tmp_path / "run"
    train = subprocess.run(
        [sys.executable, "-m", "sli.train.cli", "all", "--out", str(out), "--ray", address],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert train.returncode == 2 and len(train.stderr.strip().splitlines()) == 1
    assert "cannot reach a Ray head" in train.stderr and not out.exists()


def test_a_port_that_is_not_ray_is_given_up_on(tmp_path):
    with socket.socket() as listener:  # accepts connections, never answers
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        address = f"127.0.0.1:{listener.getsockname()[1]}"
        result = sli_eval("--planner", "expert", "--episodes", "1", "--ray", address)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"sli-eval: error: --ray {address}: no Ray cluster answered in 15 s"
    ]


def test_ray_missing_names_the_extra():
    code = "import sys; sys.modules['ray'] = None; from sli.train.eval_cli import main; "
    code += "sys.exit(main(['--planner', 'expert', '--episodes', '1', '--ray', 'local']))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"sli-eval: error: --ray needs Ray, which is not installed: {EXTRA}"
    ]
