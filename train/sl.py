"""Supervised training of the interaction module (SLI) on labelled situations.

Input: the pedestrian map and the planner's next command; output: beep / no beep. Cross-entropy
with the beep class weighted by sqrt(no-beep / beep) (beeps are rare; the full inverse ratio
would trade too much precision for recall), mirror augmentation, Adam. The held-out split is by
episode (every situation of an episode is on one side), so neighbouring steps of one episode
cannot leak into the test set.

The robot beeps when P(beep) >= `sli.spec.BEEP_THRESHOLD`. After training, a decision threshold
is chosen on a validation split (episodes taken from the training side, never the test set) and
folded into the beep logit's bias, so that BEEP_THRESHOLD in the exported model means that
threshold. It is the highest that still catches `recall_target` of the validation beeps: a missed
beep can be a collision, a spurious one is only noise, so the operating point is set by the
misses it allows, not by F1, which weighs both alike. The oracle's labels come in runs over
consecutive steps (a beep helps from the step it would first help until the danger has passed)
and the module decides again every step, so one missed step is rarely a collision
(docs/experiments.md has the figures behind `recall_target`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from sli.models import BEEP_CLASS, InteractionNet
from sli.spec import BEEP_THRESHOLD
from sli.train.arrays import Columns, take
from sli.train.batches import minibatches, mirror_action, mirror_half, mirror_maps, to_tensors

SLI_KEYS = ("ped_map", "command", "label")


@dataclass(frozen=True)
class SLConfig:
    epochs: int = 60  # the paper trains 10,000 epochs; this CPU affords far fewer ...
    batch_size: int = 1024  # paper
    lr: float = 1e-3  # ... so Adam runs at 10x the paper's 1e-4 to converge in them
    held_out: float = 0.1  # fraction of episodes kept for the test set
    validation: float = 0.1  # fraction of the training episodes that calibrate the threshold
    threshold: float = BEEP_THRESHOLD  # P(beep) at which the module beeps (as sli-eval)
    recall_target: float = 0.85  # fraction of validation beeps the calibrated threshold catches


def split_by_episode(columns: Columns, held_out: float, seed: int) -> tuple[Columns, Columns]:
    """(train, test): a seeded random `held_out` fraction of the episodes goes to test."""
    episodes = np.unique(
        np.stack([columns["scenario"].astype(np.int64), columns["seed"]], 1), axis=0
    )
    rng = np.random.default_rng(seed)
    n_test = max(1, round(held_out * len(episodes))) if held_out > 0 else 0
    test_eps = episodes[rng.permutation(len(episodes))[:n_test]]
    key = columns["scenario"].astype(np.int64) * 10**12 + columns["seed"]
    test = np.isin(key, test_eps[:, 0] * 10**12 + test_eps[:, 1])
    return take(columns, np.flatnonzero(~test)), take(columns, np.flatnonzero(test))


def binary_metrics(label: np.ndarray, predicted: np.ndarray) -> dict[str, float]:
    tp = int(((predicted == 1) & (label == 1)).sum())
    fp = int(((predicted == 1) & (label == 0)).sum())
    fn = int(((predicted == 0) & (label == 1)).sum())
    n = len(label)
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    accuracy = float((predicted == label).mean()) if n else 0.0
    return {"accuracy": accuracy, "precision": precision, "recall": recall, "f1": f1, "n": n}


@torch.no_grad()
def beep_probabilities(net: InteractionNet, columns: Columns, batch: int = 2048) -> np.ndarray:
    net.eval()
    t = to_tensors(columns, ("ped_map", "command"))
    out = []
    for start in range(0, len(columns["label"]), batch):
        ped = t["ped_map"][start : start + batch].to(torch.float32)
        out.append(net.beep_probability(ped, t["command"][start : start + batch])[:, 0].numpy())
    return np.concatenate(out) if out else np.zeros(0, np.float32)


def evaluate_sli(net: InteractionNet, columns: Columns, threshold: float) -> dict[str, float]:
    predicted = (beep_probabilities(net, columns) >= threshold).astype(np.int8)
    return binary_metrics(columns["label"], predicted)


def train_sli(
    net: InteractionNet,
    train: Columns,
    config: SLConfig,
    seed: int,
    log: Callable[[str], None] = lambda s: None,
    log_every: int = 25,
) -> list[float]:
    """Train `net` in place; returns the mean loss of every epoch."""
    t = to_tensors(train, SLI_KEYS)
    labels = t["label"].to(torch.long)
    n = len(labels)
    n_beep = int((labels == BEEP_CLASS).sum())
    ratio = (n - n_beep) / n_beep if n_beep else 1.0
    weight = torch.ones(2)
    weight[BEEP_CLASS] = math.sqrt(max(ratio, 1.0))
    criterion = torch.nn.CrossEntropyLoss(weight=weight)
    optimiser = torch.optim.Adam(net.parameters(), lr=config.lr)
    rng = np.random.default_rng(seed)
    net.train()
    losses = []
    start = time.monotonic()
    seen = 0
    for epoch in range(config.epochs):
        total = 0.0
        for index in minibatches(n, config.batch_size, rng):
            idx = torch.from_numpy(index)
            ped = t["ped_map"][idx].to(torch.float32)
            command = t["command"][idx].clone()
            mirror = mirror_half(len(index), rng)
            if mirror.any():
                ped[mirror] = mirror_maps(ped[mirror], 2)
                command[mirror] = mirror_action(command[mirror])
            loss = criterion(net(ped, command), labels[idx])
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(index)
            seen += len(index)
        losses.append(total / n)
        if (epoch + 1) % log_every == 0 or epoch + 1 == config.epochs:
            rate = seen / (time.monotonic() - start)
            log(
                f"sl epoch {epoch + 1}/{config.epochs} loss {losses[-1]:.4f} ({rate:.0f} samples/s)"
            )
    net.eval()
    return losses


def calibrate(net: InteractionNet, validation: Columns, recall_target: float) -> float:
    """Fold the highest threshold whose recall on `validation` reaches `recall_target` into the
    beep bias, so that P(beep) >= BEEP_THRESHOLD of the result means P(beep) >= that threshold of
    `net` as it was; returns that threshold (BEEP_THRESHOLD, nothing folded, when `validation`
    holds no beep)."""
    p = beep_probabilities(net, validation)
    beeps = validation["label"] == BEEP_CLASS
    if not beeps.any():
        return BEEP_THRESHOLD
    grid = np.round(np.arange(0.05, 0.96, 0.05), 2)
    recall = np.array([(p[beeps] >= t).mean() for t in grid])
    best = float(grid[recall >= recall_target].max(initial=grid[0]))
    with torch.no_grad():
        net.out.bias[BEEP_CLASS] -= _logit(best) - _logit(BEEP_THRESHOLD)
    return best


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))
