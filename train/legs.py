"""`sli-train legs`: train the leg classifier of `sli.perception` and measure it on real scans.

    sli-train legs [--domain real|sim] [--data ../shared/data/laser/legs] [-o FILE]
    sli-train legs --evaluate [--model real|sim|FILE]  (held-out figures of a classifier)

Training uses the real annotated bags except the held-out ones (positive bag HELD_OUT_POSITIVE
and the last HELD_OUT_NEGATIVE fraction of every negative topic) and, for the simulator's
lasers (`--domain sim`), the simulator's two-leg pedestrians too (random worlds, seeds from
100000 up, away from the evaluation seeds), which take SIM_SHARE of the loss. The default
`--domain real` writes the bundled `legs.onnx`, `--domain sim` the bundled `legs_sim.onnx`.
The model is scikit-learn's histogram gradient boosting on `sli.perception.features`, exported
to ONNX by skl2onnx (training extras only: the robot runs it on onnxruntime). Its threshold is
the lowest one that keeps false legs on the training negative scans at or under
TARGET_FP_PER_SCAN, counted on out-of-fold scores: the training negative scans (bag order: each
topic in time order, the topics back to back) are cut into THRESHOLD_FOLDS contiguous blocks,
and each block is scored by a model refitted without it (same seed, rounds and other data). A
model's own scores of its training scans are too low a bar: that threshold lets several times
the target through on held-out scans.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from sli.options.numbers import SEED_MAX, integer
from sli.options.paths import writable_file
from sli.perception.classifier import (
    BUNDLED,
    ClassifierError,
    LegClassifier,
    LegScorer,
    bundled_classifier,
    load_classifier,
)
from sli.perception.detector import LegDetector
from sli.perception.segmentation import Segmenter
from sli.train.leg_data import (
    LABEL_MATCH_M,
    AnnotatedScan,
    label_real,
    label_simulated,
    read_negative_bag,
    read_positive_bag,
    simulated_scans,
)

DEFAULT_SHARED = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
POSITIVE_BAGS = (3, 4, 6, 7)
HELD_OUT_POSITIVE = 7
HELD_OUT_NEGATIVE = 0.3  # the last 30 % of each negative topic, in time order
TARGET_FP_PER_SCAN = 0.3  # the bound on false legs per negative scan
SIM_SHARE = 0.3  # --domain sim: of the training loss, simulated clusters; the rest real ones
SIM_SEEDS = range(100_000, 100_150)
THRESHOLD_FOLDS = 5  # contiguous blocks of the training negative scans, for the threshold
MAX_ITERATIONS = 10_000  # boosting rounds; the bundled classifier took 100
ONNX_OPSETS = {"": 17, "ai.onnx.ml": 3}  # the TreeEnsembleClassifier onnxruntime runs
EXPORT_TOLERANCE = 1e-4  # leg probability, exported model against scikit-learn's


def add_legs_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "legs",
        help="train the leg classifier (real annotated scans, and simulated legs for the "
        "simulator's)",
        description=__doc__.split("\n\n")[2],
    )
    p.add_argument(
        "--domain",
        choices=tuple(BUNDLED),
        default="real",
        help="real: the real scans only, for real lasers (default); sim: with simulated legs, "
        "for the simulator",
    )
    p.add_argument("--data", type=Path, default=None, help="folder of the annotated leg bags")
    p.add_argument(
        "-o", "--output", type=writable_file, default=None, help="classifier file to write"
    )
    p.add_argument("--evaluate", action="store_true", help="only evaluate --model on held-out")
    p.add_argument("--model", default="real", help="classifier for --evaluate: real, sim or a file")
    p.add_argument("--seed", type=integer(0, SEED_MAX), default=0)
    p.add_argument(
        "--iterations",
        type=integer(1, MAX_ITERATIONS),
        default=100,
        help="boosting rounds, one tree each (default 100)",
    )
    p.set_defaults(func=_run)


def _usage(message: str) -> Exception:
    from sli.train.commands import UsageError

    return UsageError(message)


def _data_dir(args: argparse.Namespace) -> Path:
    shared = Path(os.environ.get("SLI_SHARED_DATA", DEFAULT_SHARED))
    data = args.data or shared / "laser" / "legs"
    missing = [f"positive_{b}_extracted.bag" for b in POSITIVE_BAGS] + ["negative_2.bag"]
    missing = [name for name in missing if not (data / name).is_file()]
    if missing:
        raise _usage(f"{data}: missing {', '.join(missing)}")
    return data


def split_real(data: Path) -> tuple[dict, dict]:
    """(training, held-out) real scans: {"positive": [...], "negative": [...]} each."""
    train: dict[str, list[AnnotatedScan]] = {"positive": [], "negative": []}
    held: dict[str, list[AnnotatedScan]] = {"positive": [], "negative": []}
    for bag in POSITIVE_BAGS:
        scans = read_positive_bag(data / f"positive_{bag}_extracted.bag")
        (held if bag == HELD_OUT_POSITIVE else train)["positive"] += scans
    for scans in read_negative_bag(data / "negative_2.bag").values():
        cut = round(len(scans) * (1.0 - HELD_OUT_NEGATIVE))
        train["negative"] += scans[:cut]
        held["negative"] += scans[cut:]
    return train, held


def evaluate_real(detector: LegDetector, positive: list, negative: list) -> dict:
    """Leg recall within LABEL_MATCH_M on annotated scans, false legs per negative scan."""
    found = total = 0
    for scan in positive:
        legs = detector(scan.ranges, scan.angles).positions
        total += len(scan.legs)
        if len(legs) and len(scan.legs):
            d = np.hypot(*(scan.legs[:, None] - legs[None]).transpose(2, 0, 1))
            found += int((d.min(1) <= LABEL_MATCH_M).sum())
    false = sum(len(detector(s.ranges, s.angles).positions) for s in negative)
    return {
        "positive_scans": len(positive),
        "annotated_legs": total,
        "recall": round(found / max(total, 1), 4),
        "negative_scans": len(negative),
        "false_legs_per_scan": round(false / max(len(negative), 1), 4),
    }


def _balanced(labels: np.ndarray, share: float) -> np.ndarray:
    """Sample weights that give each class half of `share` of the total weight."""
    pos = max(float(labels.sum()), 1.0)
    neg = max(len(labels) - pos, 1.0)
    return np.where(labels == 1, 0.5 / pos, 0.5 / neg) * share


def fit_classifier(
    features: np.ndarray, labels: np.ndarray, weights: np.ndarray, seed: int, iterations: int
) -> LegClassifier:
    from skl2onnx import to_onnx
    from sklearn.ensemble import HistGradientBoostingClassifier

    # A fixed number of rounds, no early stopping: its validation split would depend on the
    # data's size, so that the out-of-fold refits would not be the same recipe.
    trees = HistGradientBoostingClassifier(
        max_iter=iterations, early_stopping=False, random_state=seed
    )
    trees.fit(features, labels, sample_weight=weights / weights.mean())
    model = to_onnx(trees, features[:1], options={"zipmap": False}, target_opset=ONNX_OPSETS)
    classifier = LegClassifier(model.SerializeToString(), 0.5)
    # onnxruntime compares float32 features where scikit-learn compared float64 bin edges.
    gap = np.abs(classifier.probabilities(features) - trees.predict_proba(features)[:, 1])
    if len(gap) and gap.max() > EXPORT_TOLERANCE:
        raise RuntimeError(f"the exported trees differ from scikit-learn's by {gap.max():.2g}")
    return classifier


def save_classifier(classifier: LegClassifier, path: Path) -> None:
    """Write the model with its feature names, threshold and provenance, all at once."""
    import onnx

    model = onnx.load_from_string(classifier.model)
    del model.metadata_props[:]
    for key, value in classifier.metadata().items():
        model.metadata_props.add(key=key, value=value)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(model.SerializeToString())
    os.replace(tmp, path)


def threshold_at(probabilities: np.ndarray, neg_scans: int) -> float:
    """The lowest threshold with at most TARGET_FP_PER_SCAN false legs per negative scan, given
    the leg probabilities of every cluster of `neg_scans` negative scans."""
    prob = np.sort(np.asarray(probabilities, np.float64))[::-1]
    allowed = int(TARGET_FP_PER_SCAN * neg_scans)
    threshold = float(prob[allowed]) if allowed < len(prob) else 0.05
    return float(np.clip(np.nextafter(threshold, 1.0), 0.05, 0.99))


def fold_blocks(count: int, folds: int) -> list[range]:
    """`folds` contiguous, nearly equal blocks of range(count) (fewer when count < folds)."""
    edges = np.linspace(0, count, min(folds, count) + 1).round().astype(int)
    return [range(a, b) for a, b in itertools.pairwise(edges)]


def out_of_fold_probabilities(
    fit: Callable[[np.ndarray], LegScorer], negatives: Sequence[np.ndarray], folds: int
) -> np.ndarray:
    """Leg probabilities of the negative clusters, each block of scans scored by `fit(kept)`:
    a classifier trained with the negative clusters of the other blocks only (`negatives`: one
    feature array per scan, in time order)."""
    dims = negatives[0].shape[1] if len(negatives) else 0
    scores = []
    for block in fold_blocks(len(negatives), folds):
        kept = [f for i, f in enumerate(negatives) if i not in block]
        left = [negatives[i] for i in block]
        classifier = fit(np.concatenate(kept) if kept else np.zeros((0, dims), np.float32))
        scores.append(classifier.probabilities(np.concatenate(left)))
    return np.concatenate(scores) if scores else np.zeros(0)


def train_classifier(
    data: Path, seed: int, iterations: int, domain: str
) -> tuple[LegClassifier, dict]:
    segmenter = Segmenter()
    train, held = split_real(data)
    fp, lp = label_real(train["positive"], segmenter)
    negatives = [label_real([scan], segmenter)[0] for scan in train["negative"]]
    fn = np.concatenate(negatives)
    sim_share = SIM_SHARE if domain == "sim" else 0.0
    fs, ls = np.zeros((0, fp.shape[1]), np.float32), np.zeros(0)
    if sim_share:
        from sli.sim.params import SimParams

        fs, ls = label_simulated(simulated_scans(SIM_SEEDS), segmenter, SimParams().leg_radius)

    def fit(neg: np.ndarray) -> LegClassifier:
        features = np.concatenate([fp, neg, fs]).astype(np.float32)
        real = np.concatenate([lp, np.zeros(len(neg))])
        labels = np.concatenate([real, ls])
        weights = np.concatenate([_balanced(real, 1.0 - sim_share), _balanced(ls, sim_share)])
        return fit_classifier(features, labels, weights, seed, iterations)

    classifier = fit(fn)
    in_sample = threshold_at(classifier.probabilities(fn), len(negatives))
    oof = out_of_fold_probabilities(fit, negatives, THRESHOLD_FOLDS)
    classifier.threshold = threshold_at(oof, len(negatives))
    counts = {
        "real_leg_clusters": int(lp.sum()),
        "real_negative_clusters": len(fn),
        "sim_leg_clusters": int(ls.sum()),
        "sim_negative_clusters": int(len(ls) - ls.sum()),
    }
    classifier.provenance = {
        "command": "sli-train legs",
        "seed": seed,
        "model": "scikit-learn HistGradientBoostingClassifier",
        "domain": domain,
        "iterations": iterations,
        "sim_share": sim_share,
        "target_false_legs_per_scan": TARGET_FP_PER_SCAN,
        "threshold_rule": (
            f"out-of-fold: {THRESHOLD_FOLDS} contiguous blocks of the training negative scans"
        ),
        "in_sample_threshold": round(in_sample, 4),
        "held_out_positive_bag": HELD_OUT_POSITIVE,
        "held_out_negative_fraction": HELD_OUT_NEGATIVE,
        **({"sim_seeds": [SIM_SEEDS.start, SIM_SEEDS.stop]} if sim_share else {}),
        "training": counts,
    }
    figures = evaluate_real(LegDetector(classifier, segmenter), held["positive"], held["negative"])
    classifier.provenance["held_out"] = figures
    detector = LegDetector(_with_threshold(classifier, in_sample), segmenter)
    at_in_sample = evaluate_real(detector, held["positive"], held["negative"])
    classifier.provenance["held_out_at_in_sample_threshold"] = at_in_sample
    return classifier, figures


def _with_threshold(classifier: LegClassifier, threshold: float) -> LegClassifier:
    return LegClassifier(classifier.model, threshold)


def _run(args: argparse.Namespace, command: str) -> None:
    data = _data_dir(args)
    if args.evaluate:
        try:
            classifier = load_classifier(args.model)
        except ClassifierError as exc:
            raise _usage(str(exc)) from None
        _, held = split_real(data)
        figures = evaluate_real(LegDetector(classifier), held["positive"], held["negative"])
    else:
        out = args.output or bundled_classifier(args.domain)
        classifier, figures = train_classifier(data, args.seed, args.iterations, args.domain)
        classifier.provenance["command"] = command
        save_classifier(classifier, out)
        print(f"wrote {out} (threshold {classifier.threshold:.3f})")
    print(json.dumps({"held_out": figures}))
