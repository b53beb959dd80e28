"""`sli-train all --smoke`: every stage of the training pipeline on tiny sizes, end to end
through the console entry point; a rerun resumes (every stage already done); the result ships
through `tools/ship_model.py` as a model the runtime loads."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from locations import ROOT

from sli.models import load_checkpoint
from sli.runtime.policy import Policy
from sli.train.envs import EnvConfig
from sli.train.labels import load_labels
from sli.train.pipeline import LABEL_SEED_BASE, PipelineConfig
from sli.train.ppo import PPOConfig

STAGES = [
    "collect",
    "bc",
    "dagger1",
    "labels",
    "sl",
    "export",
    "ppo",
    "export_ppo",
    "relabel",
    "sl_ppo",
    "export_final",
]
OUTPUTS = [
    "data/bc0.npz",
    "data/bc1.npz",
    "ckpt/bc.pt",
    "ckpt/dagger1.pt",
    "data/labels.npz",
    "ckpt/imitation.pt",
    "sl_metrics.json",
    "model_imitation.onnx",
    "ckpt/ppo.pt",
    "ppo_log.csv",
    "curves.png",
    "model_ppo.onnx",
    "data/labels_ppo.npz",
    "ckpt/final.pt",
    "sl_ppo_metrics.json",
    "model_final.onnx",
]


def _same(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    pairs = zip(a.state_dict().values(), b.state_dict().values(), strict=True)
    return all(torch.equal(x, y) for x, y in pairs)


def _train(out: Path, *extra: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sli.train.cli", "all", "--smoke", "--out", str(out), *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=900)


def _ship(*args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, str(ROOT / "tools" / "ship_model.py"), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("smoke") / "run"
    return out, _train(out)


def test_smoke_pipeline_runs_every_stage_resumes_and_ships(smoke_run, tmp_path):
    out, first = smoke_run
    assert first.returncode == 0, first.stderr[-3000:]
    assert [p for p in OUTPUTS if not (out / p).is_file()] == []
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["stages"]) == STAGES
    balance = summary["labels"]["balance"]
    assert balance["beep"] + balance["no_beep"] == balance["samples"] > 0

    again = _train(out)
    assert again.returncode == 0, again.stderr[-3000:]
    assert again.stderr.count("done already") == len(STAGES)

    shipped = tmp_path / "shipped"
    shipped.mkdir()
    done = _ship(str(out), "--stage", "final", "--into", str(shipped))
    assert done.returncode == 0, done.stderr
    policy = Policy.load(shipped / "default.onnx")
    doc = json.loads((shipped / "default.json").read_text())
    assert doc["file_sha256"] == policy.metadata["file_sha256"]
    assert doc["stage"] == "final" and doc["ppo"] is not None and doc["arch"] == "compact"
    assert doc["sl_held_out"] == summary["sl_ppo"]["test"]
    # the final model: PPO's planner, beside an SLI trained again on that planner's situations
    ppo, final = (load_checkpoint(out / f"ckpt/{n}.pt") for n in ("ppo", "final"))
    assert _same(final.planner, ppo.planner) and not _same(final.interaction, ppo.interaction)
    assert set(doc["stages_seconds"]) == set(STAGES)
    # the resumed PPO stage is timed by its iterations, not by the call that found them done
    with open(out / "ppo_log.csv", newline="") as f:
        wall = sum(float(row["wall_s"]) for row in csv.DictReader(f))
    assert doc["stages_seconds"]["ppo"] == round(wall, 1) > 0


def test_sli_dagger_rounds_train_the_sli_again_on_the_situations_it_beeps_in(smoke_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(smoke_run[0], out)
    for name in ("ckpt/final.pt", "sl_ppo_metrics.json", "model_final.onnx"):
        (out / name).unlink()
    done = _train(out, "--sli-dagger-rounds", "2")
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    lines = done.stderr.splitlines()
    ran = [line.split("]")[1].strip("[ ") for line in lines if line.endswith("] starting")]
    assert ran == ["relabel1", "sl_ppo1", "relabel2", "sl_ppo2", "export_final"]
    last = json.loads((out / "sl_ppo2_metrics.json").read_text())
    assert last["labels"] == ["labels_ppo.npz", "labels_ppo1.npz", "labels_ppo2.npz"]
    sizes = [len(load_labels(out / "data" / name)["label"]) for name in last["labels"]]
    assert last["balance"]["samples"] == sum(sizes) > sizes[0]
    # round 2's episodes beeped by round 1's SLI; the final one is a new SLI beside PPO's planner
    ppo, one, final = (load_checkpoint(out / f"ckpt/{n}.pt") for n in ("ppo", "sli1", "final"))
    assert _same(final.planner, ppo.planner) and _same(one.planner, ppo.planner)
    assert not _same(final.interaction, one.interaction)
    assert summary["relabel2"]["episodes"] > 0
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    assert _ship(str(out), "--stage", "final", "--into", str(shipped)).returncode == 0
    doc = json.loads((shipped / "default.json").read_text())
    assert doc["sl_held_out"] == summary["sl_ppo2"]["test"]
    assert doc["label_balance"]["samples"] == sum(sizes)


def test_sli_dagger_rounds_may_not_reach_the_validation_seeds():
    assert PipelineConfig(sli_dagger_rounds=124).sli_dagger_rounds == 124
    with pytest.raises(ValueError, match=r"125 SLI DAgger rounds reach into the validation"):
        PipelineConfig(sli_dagger_rounds=125)


def test_a_start_checkpoint_is_continued_by_dagger_and_keeps_its_sli(tmp_path):
    start, out = tmp_path / "start.pt", tmp_path / "run"
    init = [sys.executable, "-m", "sli.train.cli", "init", "--seed", "3", "-o", str(start)]
    assert subprocess.run(init, capture_output=True, timeout=300).returncode == 0
    done = _train(out, "--start", str(start))
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    replaced = {"bc": "start", "labels": None}
    assert list(summary["stages"]) == [replaced.get(s, s) for s in STAGES if replaced.get(s, s)]
    assert not (out / "data/labels.npz").exists()
    first, imitation = load_checkpoint(start), load_checkpoint(out / "ckpt/imitation.pt")
    assert _same(imitation.interaction, first.interaction)
    assert not _same(imitation.planner, first.planner)  # the DAgger round trained it
    assert summary["sl"]["sha256"] == first.sha256
    shipped = tmp_path / "shipped"
    shipped.mkdir()
    assert _ship(str(out), "--stage", "imitation", "--into", str(shipped)).returncode == 0
    doc = json.loads((shipped / "default.json").read_text())
    assert doc["sl_held_out"] is None and doc["sli_kept_from"] == str(start.resolve())


def test_a_start_that_is_not_a_checkpoint_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    done = _train(tmp_path / "run", "--start", str(bad))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "--start:" in lines[0] and "bad.pt" in lines[0]
    assert not (tmp_path / "run").exists()


def test_shipping_a_missing_model_is_one_line_and_writes_nothing(tmp_path):
    done = _ship(str(tmp_path), "--into", str(tmp_path))
    assert done.returncode == 2
    assert done.stderr.startswith("ship_model: error: model not found")
    assert len(done.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_shipping_a_run_without_its_summary_is_one_line_and_writes_nothing(tmp_path):
    run, into = tmp_path / "run", tmp_path / "into"
    run.mkdir()
    into.mkdir()
    shutil.copyfile(ROOT / "runtime" / "models" / "default.onnx", run / "model_imitation.onnx")
    done = _ship(str(run), "--into", str(into))
    assert done.returncode == 2
    assert done.stderr.startswith("ship_model: error:") and "summary.json" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert list(into.iterdir()) == []


def test_dagger_rounds_may_not_reach_the_ppo_seeds():
    # Round r collects from seed 1,000,000 + 100,000 r; PPO starts at 1,700,000.
    assert PipelineConfig(dagger_rounds=6).dagger_rounds == 6
    with pytest.raises(ValueError, match=r"7 DAgger rounds of 150 episodes reach seed 1700150"):
        PipelineConfig(dagger_rounds=7)
    with pytest.raises(ValueError, match="into the PPO"):
        PipelineConfig(dagger_episodes=200_000)


def test_ppo_seeds_may_not_reach_the_label_seeds():
    late = PPOConfig(env=EnvConfig(seed_end=LABEL_SEED_BASE + 1))
    with pytest.raises(ValueError, match=r"PPO seeds may reach 1900000, into the label seeds"):
        PipelineConfig(ppo=late)


def test_label_batches_may_not_reach_the_relabel_seeds():
    assert PipelineConfig(label_episodes=12_500).label_episodes == 12_500
    with pytest.raises(ValueError, match=r"4 label batches of 12501 episodes reach into the rel"):
        PipelineConfig(label_episodes=12_501)


def test_shipping_a_stage_the_run_never_reached_is_one_line_and_writes_nothing(tmp_path):
    run, into = tmp_path / "run", tmp_path / "into"
    run.mkdir()
    into.mkdir()
    shutil.copyfile(ROOT / "runtime" / "models" / "default.onnx", run / "model_imitation.onnx")
    summary = {"command": "sli-train all", "config": {"seed": 0, "arch": "compact"}, "stages": {}}
    (run / "summary.json").write_text(json.dumps(summary))
    done = _ship(str(run), "--stage", "final", "--into", str(into))
    assert done.returncode == 2
    assert done.stderr.startswith("ship_model: error: model not found")
    assert "model_final.onnx" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    # the model is there but the summary has no SL training of the final stage
    shutil.copyfile(run / "model_imitation.onnx", run / "model_final.onnx")
    done = _ship(str(run), "--stage", "final", "--into", str(into))
    assert done.returncode == 2
    assert done.stderr.startswith("ship_model: error:") and "sl_ppo" in done.stderr
    assert list(into.iterdir()) == []
