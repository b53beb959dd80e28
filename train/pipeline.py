"""`sli-train all --out DIR`: the whole training pipeline, resumable stage by stage.

Stages (each writes its result under DIR and is skipped when that result exists, so an
interrupted run continues where it stopped):

1. collect  data/bc0.npz                  noisy-expert episodes (both scenarios)
2. bc       ckpt/bc.pt                    behaviour cloning from the expert
3. dagger   data/bc{r}.npz, ckpt/dagger{r}.pt   learned-planner episodes, expert labels
4. labels   data/labels.npz               SLI situations from episodes driven by the imitation
                                          planner, labelled by the oracle under its commands
                                          (`sl_samples` of them, from both scenarios)
5. sl       ckpt/imitation.pt, sl_metrics.json   SLI supervised training, held-out metrics
6. export   model_imitation.onnx          sli-export of planner + SLI
7. ppo      ckpt/ppo.pt, ppo_log.csv, curves.png, model_ppo.onnx  PPO with SLI in the loop
                                          and the expert term (`PIPELINE_EXPERT_COEF`)
8. relabel  data/labels_ppo.npz           SLI situations again, from episodes driven by the PPO
                                          planner, labelled under its commands
9. sl_ppo   ckpt/final.pt, sl_ppo_metrics.json   a new SLI trained on them, beside the PPO planner
   or, with `sli_dagger_rounds` R > 0, DAgger for the SLI instead, rounds r = 1..R:
   relabel{r}  data/labels_ppo{r}.npz     situations from episodes where the PPO planner drives
                                          and the previous round's SLI (round 1: the one PPO
                                          trained beside) beeps on the robot's beep path, the
                                          oracle labelling only
   sl_ppo{r}   ckpt/sli{r}.pt (round R: ckpt/final.pt), sl_ppo{r}_metrics.json   a new SLI
                                          trained on labels_ppo.npz and rounds 1..r
10. export_final  model_final.onnx        sli-export of the PPO planner + the last SLI

With `start` (`sli-train all --start CHECKPOINT`), the DAgger rounds continue that checkpoint's
planner instead of behaviour cloning a new one (stage `start` writes it as ckpt/bc.pt), and its
SLI stays: stage `sl` puts it beside the last DAgger planner, with no `labels` stage.

`summary.json` collects class balance, SL metrics, PPO figures and the time of every stage.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from sli.models import build_networks, load_checkpoint, make_provenance, save_checkpoint
from sli.train import arrays
from sli.train.collect import TRAIN_SEED_BASE, CollectConfig, collect, episode_jobs
from sli.train.imitation import BCConfig, PlannerDriver, train_bc
from sli.train.labels import class_balance, load_labels, save_labels
from sli.train.oracle import OracleConfig
from sli.train.ppo import PPOConfig, train_ppo
from sli.train.processes import Workers
from sli.train.progress import Progress, log
from sli.train.sl import SLConfig, calibrate, evaluate_sli, split_by_episode, train_sli

SCENARIOS = ("random", "circular")
MAX_LABEL_BATCHES = 4
# Collection round r (0 = expert data, then DAgger) uses episode seeds from
# TRAIN_SEED_BASE + r * ROUND_SEED_STRIDE; the oracle's situations start at LABEL_SEED_BASE.
ROUND_SEED_STRIDE = 100_000
LABEL_SEED_BASE = TRAIN_SEED_BASE + 900_000
# The relabel stage's situations, driven by the PPO planner, come from seeds of their own.
RELABEL_SEED_BASE = LABEL_SEED_BASE + 50_000
# Model choices are measured on episodes from here up; no training episode may reach them.
VALIDATION_SEED_BASE = 2_000_000


PIPELINE_EXPERT_COEF = 2.0
# The SLI's labels ask for a beep only where it cannot wait 3 control steps: an SLI trained on
# them beeps less, at the same success, than on the oracle's default (MODEL_CARD.md, "Labels
# that wait").
PIPELINE_ORACLE_WAIT_STEPS = 3


@dataclass(frozen=True)
class PipelineConfig:
    arch: str = "compact"
    seed: int = 0
    workers: int = 2
    ray: str | None = None  # a Ray address, auto or local: collection and PPO run there
    collect_episodes: int = 150  # per scenario, expert-driven
    dagger_rounds: int = 6
    dagger_episodes: int = 50  # per scenario and round
    dagger_beta: float = 0.2  # probability that the expert drives a DAgger step
    # How the robot beeps while imitation data is collected: by FD(1.0), except in a share of
    # the episodes where nobody is asked to yield, so the planner also learns to dodge
    # (MODEL_CARD.md has what each choice gave).
    collect_beep: str = "fd:1.0"
    collect_silent_prob: float = 0.5
    label_episodes: int = 100  # per scenario, driven by the imitation planner
    label_prob: float = 0.5  # probability that a step of those episodes is labelled
    sl_samples: int = 10_000
    bc: BCConfig = field(default_factory=lambda: BCConfig(epochs=12))
    dagger_bc: BCConfig = field(default_factory=lambda: BCConfig(epochs=4))
    sl: SLConfig = field(default_factory=SLConfig)
    # PPO holds the planner near the expert on its own states: the only PPO recipe measured
    # not to lose SLI success (MODEL_CARD.md, "PPO with an expert term").
    ppo: PPOConfig = field(default_factory=lambda: PPOConfig(expert_coef=PIPELINE_EXPERT_COEF))
    start: str | None = None  # a checkpoint whose planner DAgger continues, keeping its SLI
    # DAgger rounds for the SLI after PPO: it beeps in the loop, the oracle labels what it meets.
    sli_dagger_rounds: int = 0
    oracle: OracleConfig = field(  # the SLI's labeller
        default_factory=lambda: OracleConfig(wait_steps=PIPELINE_ORACLE_WAIT_STEPS)
    )

    def __post_init__(self) -> None:
        # Every stage must see episodes of its own: a round whose seeds ran into the PPO or
        # label ranges would silently train on the same worlds twice.
        per_round = max(self.collect_episodes, self.dagger_episodes)
        end = TRAIN_SEED_BASE + ROUND_SEED_STRIDE * self.dagger_rounds + per_round
        if per_round > ROUND_SEED_STRIDE or end > min(self.ppo.env.seed_base, LABEL_SEED_BASE):
            raise ValueError(
                f"{self.dagger_rounds} DAgger rounds of {per_round} episodes reach seed {end}, "
                f"into the PPO ({self.ppo.env.seed_base}+) or label ({LABEL_SEED_BASE}+) seeds"
            )
        if MAX_LABEL_BATCHES * self.label_episodes > RELABEL_SEED_BASE - LABEL_SEED_BASE:
            raise ValueError(
                f"{MAX_LABEL_BATCHES} label batches of {self.label_episodes} episodes reach "
                f"into the relabel seeds ({RELABEL_SEED_BASE}+)"
            )
        if _relabel_seed_base(self.sli_dagger_rounds + 1, self) > VALIDATION_SEED_BASE:
            raise ValueError(
                f"{self.sli_dagger_rounds} SLI DAgger rounds reach into the validation seeds "
                f"({VALIDATION_SEED_BASE}+)"
            )
        if self.ppo.env.seed_end > LABEL_SEED_BASE:
            raise ValueError(
                f"PPO seeds may reach {self.ppo.env.seed_end - 1}, into the label seeds "
                f"({LABEL_SEED_BASE}+)"
            )

    @classmethod
    def smoke(cls) -> PipelineConfig:
        """Minutes on 2 cores: every stage runs, on tiny sizes."""
        return cls(
            collect_episodes=2,
            dagger_rounds=1,
            dagger_episodes=1,
            label_episodes=2,
            sl_samples=100,
            bc=BCConfig(epochs=1),
            dagger_bc=BCConfig(epochs=1),
            sl=SLConfig(epochs=3),
            ppo=dataclasses.replace(PPOConfig.smoke(), expert_coef=PIPELINE_EXPERT_COEF),
        )


@dataclass(frozen=True)
class SLStage:
    """Where one SLI training reads and writes: labels under data/, the checkpoint under ckpt/,
    and the seeds of the episodes its situations come from."""

    labels: str
    checkpoint: str
    metrics: str
    seed_base: int
    trains_on: tuple[str, ...] = ()  # label files of earlier stages the SLI also learns from
    sli_beeps: bool = False  # the situations' episodes beep by the driver checkpoint's SLI


def run_pipeline(out: Path, config: PipelineConfig, command: str) -> dict:
    (out / "data").mkdir(parents=True, exist_ok=True)
    (out / "ckpt").mkdir(exist_ok=True)
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    summary["command"] = command
    summary["config"] = _jsonable(dataclasses.asdict(config))
    torch.manual_seed(config.seed)

    def stage(name: str, done: Path, fn) -> None:
        if done.exists():
            log(f"[{name}] done already ({done.name}), skipped")
            return
        log(f"[{name}] starting")
        start = time.monotonic()
        result = fn()
        summary.setdefault("stages", {})[name] = {"seconds": round(time.monotonic() - start, 1)}
        if result:
            summary[name] = result
        _write_json(summary_path, summary)
        log(f"[{name}] finished in {time.monotonic() - start:.0f} s")

    def export(name: str, model: str) -> None:
        onnx = out / f"model_{model}.onnx"
        stage(name, onnx, lambda: _export(out / f"ckpt/{model}.pt", onnx))

    collect_cfg = CollectConfig(
        sli_prob=0.0, beep=config.collect_beep, silent_prob=config.collect_silent_prob
    )
    stage("collect", out / "data/bc0.npz", lambda: _collect(out, 0, config, collect_cfg, None))
    if config.start is None:
        stage("bc", out / "ckpt/bc.pt", lambda: _bc(out, config, command))
    else:
        stage("start", out / "ckpt/bc.pt", lambda: _start(out, Path(config.start), command))
    previous = out / "ckpt/bc.pt"
    for r in range(1, config.dagger_rounds + 1):
        dagger_cfg = dataclasses.replace(collect_cfg, expert_prob=config.dagger_beta)
        stage(
            f"dagger{r}",
            out / f"ckpt/dagger{r}.pt",
            lambda r=r, prev=previous, c=dagger_cfg: _dagger(out, r, prev, config, c, command),
        )
        previous = out / f"ckpt/dagger{r}.pt"
    imitation = SLStage("labels.npz", "imitation.pt", "sl_metrics.json", LABEL_SEED_BASE)
    sl_done = out / "ckpt/imitation.pt"
    if config.start is None:
        stage("labels", out / "data/labels.npz", lambda: _labels(out, previous, imitation, config))
        stage("sl", sl_done, lambda: _sl(out, previous, imitation, config, command))
    else:
        stage("sl", sl_done, lambda: _keep_sli(out, previous, Path(config.start), command))
    export("export", "imitation")
    stage("ppo", out / "ckpt/ppo.pt", lambda: _ppo(out, config, command))
    export("export_ppo", "ppo")
    # The SLI above learned the imitation planner's situations; the PPO planner meets others.
    ppo = out / "ckpt/ppo.pt"
    final = SLStage("labels_ppo.npz", "final.pt", "sl_ppo_metrics.json", RELABEL_SEED_BASE)
    stage("relabel", out / "data/labels_ppo.npz", lambda: _labels(out, ppo, final, config))
    rounds = config.sli_dagger_rounds
    if rounds == 0:
        stage("sl_ppo", out / "ckpt/final.pt", lambda: _sl(out, ppo, final, config, command))
    driver, files = ppo, [final.labels]
    for r in range(1, rounds + 1):
        sl_round = SLStage(
            f"labels_ppo{r}.npz",
            "final.pt" if r == rounds else f"sli{r}.pt",
            f"sl_ppo{r}_metrics.json",
            _relabel_seed_base(r, config),
            trains_on=tuple(files),
            sli_beeps=True,
        )
        stage(
            f"relabel{r}",
            out / "data" / sl_round.labels,
            lambda d=driver, s=sl_round: _labels(out, d, s, config),
        )
        stage(
            f"sl_ppo{r}",
            out / "ckpt" / sl_round.checkpoint,
            lambda s=sl_round: _sl(out, ppo, s, config, command),
        )
        driver = out / "ckpt" / sl_round.checkpoint
        files.append(sl_round.labels)
    export("export_final", "final")
    return summary


def _collect(out: Path, r: int, config: PipelineConfig, cfg: CollectConfig, driver) -> dict:
    episodes = config.collect_episodes if r == 0 else config.dagger_episodes
    base = TRAIN_SEED_BASE + ROUND_SEED_STRIDE * r
    jobs = episode_jobs(SCENARIOS, episodes, base)
    bar = Progress(f"collect round {r}", len(jobs))
    bc, _, outcomes = collect(jobs, cfg, driver, _workers(config), progress=bar.update)
    arrays.save(out / f"data/bc{r}.npz", bc)
    result = {
        "episodes": len(jobs),
        "planner_samples": len(bc["action"]),
        "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
    }
    log(f"collect round {r}: {result}")
    return result


def _planner_data(out: Path, rounds: int) -> arrays.Columns:
    return arrays.concat([arrays.load(out / f"data/bc{r}.npz", {}) for r in range(rounds + 1)])


def _bc(out: Path, config: PipelineConfig, command: str) -> dict:
    planner, interaction = build_networks(config.arch, config.seed)
    torch.manual_seed(config.seed)
    losses = train_bc(planner, _planner_data(out, 0), config.bc, config.seed, log)
    metrics = {"bc_loss": losses[-1]}
    save_checkpoint(
        out / "ckpt/bc.pt", planner, interaction, make_provenance(command, config.seed, metrics)
    )
    return {"loss": losses}


def _start(out: Path, start: Path, command: str) -> dict:
    ckpt = load_checkpoint(start)
    provenance = make_provenance(command, 0, {})
    save_checkpoint(out / "ckpt/bc.pt", ckpt.planner, ckpt.interaction, provenance)
    return {"checkpoint": str(start), "sha256": ckpt.sha256}


def _keep_sli(out: Path, planner_ckpt: Path, start: Path, command: str) -> dict:
    """The last DAgger planner beside the start checkpoint's SLI (the rounds carried it)."""
    ckpt = load_checkpoint(planner_ckpt)
    provenance = make_provenance(command, 0, {})
    save_checkpoint(out / "ckpt/imitation.pt", ckpt.planner, ckpt.interaction, provenance)
    return {"kept_from": str(start), "sha256": load_checkpoint(start).sha256}


def _dagger(
    out: Path, r: int, previous: Path, config: PipelineConfig, cfg: CollectConfig, command: str
) -> dict:
    ckpt = load_checkpoint(previous)
    result = _collect(out, r, config, cfg, PlannerDriver(ckpt.planner))
    planner = ckpt.planner
    losses = train_bc(planner, _planner_data(out, r), config.dagger_bc, config.seed + r, log)
    metrics = {"bc_loss": losses[-1]}
    save_checkpoint(
        out / f"ckpt/dagger{r}.pt",
        planner,
        ckpt.interaction,
        make_provenance(command, config.seed, metrics),
    )
    return {**result, "loss": losses}


def _relabel_seed_base(r: int, config: PipelineConfig) -> int:
    """The first episode seed of SLI DAgger round r (0: the relabel stage)."""
    return RELABEL_SEED_BASE + r * MAX_LABEL_BATCHES * config.label_episodes


def _labels(out: Path, driver_ckpt: Path, sl_stage: SLStage, config: PipelineConfig) -> dict:
    cfg = CollectConfig(
        sli_prob=config.label_prob,
        bc_stride=10**9,
        driver_beeps=sl_stage.sli_beeps,
        oracle=config.oracle,
    )
    ckpt = load_checkpoint(driver_ckpt)
    driver = PlannerDriver(ckpt.planner, ckpt.interaction if sl_stage.sli_beeps else None)
    batches, outcomes, n, episodes = [], [], 0, 0
    # Episodes that end early (a collision) hold fewer situations: batches of label_episodes
    # per scenario run until there are sl_samples.
    for batch in range(MAX_LABEL_BATCHES):
        base = sl_stage.seed_base + batch * config.label_episodes
        jobs = episode_jobs(SCENARIOS, config.label_episodes, base)
        bar = Progress(f"oracle labels, batch {batch + 1}", len(jobs))
        _, labels, done = collect(jobs, cfg, driver, _workers(config), progress=bar.update)
        batches.append(labels)
        outcomes += done
        episodes += len(jobs)
        n += len(labels["label"])
        if n >= config.sl_samples:
            break
    labels = arrays.concat(batches)
    if n > config.sl_samples:
        keep = np.sort(np.random.default_rng(config.seed).permutation(n)[: config.sl_samples])
        labels = arrays.take(labels, keep)
    save_labels(out / "data" / sl_stage.labels, labels)
    balance = class_balance(labels)
    log(f"labels: {balance}")
    return {
        "episodes": episodes,
        "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
        "balance": balance,
        "oracle": cfg.oracle.to_dict(),
    }


def _sl(
    out: Path, planner_ckpt: Path, sl_stage: SLStage, config: PipelineConfig, command: str
) -> dict:
    files = (*sl_stage.trains_on, sl_stage.labels)
    labels = arrays.concat([load_labels(out / "data" / name) for name in files])
    balance = class_balance(labels)
    train, test = split_by_episode(labels, config.sl.held_out, config.seed)
    fit, validation = split_by_episode(train, config.sl.validation, config.seed + 1)
    ckpt = load_checkpoint(planner_ckpt)
    _, interaction = build_networks(config.arch, config.seed + 1)
    torch.manual_seed(config.seed)
    start = time.monotonic()
    losses = train_sli(interaction, fit, config.sl, config.seed, log)
    elapsed = time.monotonic() - start
    threshold = calibrate(interaction, validation, config.sl.recall_target)
    log(
        f"sl: validation threshold {threshold} (recall >= {config.sl.recall_target}) "
        "folded into the beep bias"
    )
    metrics = {
        "calibrated_threshold": threshold,
        "train": evaluate_sli(interaction, train, config.sl.threshold),
        "test": evaluate_sli(interaction, test, config.sl.threshold),
        "samples_per_s": len(fit["label"]) * config.sl.epochs / elapsed,
        "final_loss": losses[-1],
        "first_loss": losses[0],
    }
    log(f"sl held-out: {metrics['test']}")
    _write_json(out / sl_stage.metrics, {"balance": balance, "labels": files, **metrics})
    flat = {f"sli_test_{k}": float(v) for k, v in metrics["test"].items()}
    save_checkpoint(
        out / "ckpt" / sl_stage.checkpoint,
        ckpt.planner,
        interaction,
        make_provenance(command, config.seed, flat),
    )
    return {"balance": balance, **metrics}


def _ppo(out: Path, config: PipelineConfig, command: str) -> dict:
    return train_ppo(
        out / "ckpt/imitation.pt", out, config.ppo, config.seed, _workers(config), command
    )


def _workers(config: PipelineConfig) -> Workers:
    return Workers(config.workers, config.ray)


def _export(checkpoint: Path, onnx: Path) -> dict:
    cmd = [sys.executable, "-m", "sli.export.cli", str(checkpoint), "-o", str(onnx)]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"sli-export failed: {done.stderr.strip() or done.stdout.strip()}")
    return {"onnx": str(onnx), "bytes": onnx.stat().st_size}


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return str(value)
    return value


def _write_json(path: Path, document: dict) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(_jsonable(document), indent=1) + "\n")
    os.replace(tmp, path)
