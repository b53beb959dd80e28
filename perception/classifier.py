"""The leg classifier: a small multilayer perceptron over cluster features, stored as arrays.

The file (`.npz`) holds the feature names it was trained on, the feature mean and scale, the
weight matrices `w0, b0, w1, b1, ...` (ReLU between layers, a logistic output), the decision
threshold and a JSON provenance string. Plain numpy runs it in a few microseconds per scan, less
than one onnxruntime call costs.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from sli.perception.features import FEATURE_NAMES


class ClassifierError(ValueError):
    """A classifier file that cannot be used; one line for users."""


def bundled_classifier() -> Path:
    return Path(str(resources.files("sli.perception") / "models" / "legs.npz"))


class LegClassifier:
    def __init__(
        self,
        mean: np.ndarray,
        scale: np.ndarray,
        layers: list[tuple[np.ndarray, np.ndarray]],
        threshold: float,
        provenance: dict | None = None,
    ) -> None:
        self.mean = np.asarray(mean, np.float32)
        self.scale = np.asarray(scale, np.float32)
        self.layers = [(np.asarray(w, np.float32), np.asarray(b, np.float32)) for w, b in layers]
        self.threshold = float(threshold)
        self.provenance = provenance or {}
        widths = [len(self.mean)] + [w.shape[1] for w, _ in self.layers]
        if widths[0] != len(FEATURE_NAMES) or widths[-1] != 1 or self.scale.shape != (widths[0],):
            raise ClassifierError(f"leg classifier layer widths {widths} do not fit the features")
        for (w, b), width in zip(self.layers, widths, strict=False):
            if w.shape[0] != width or b.shape != (w.shape[1],):
                raise ClassifierError(f"leg classifier layer widths {widths} are inconsistent")
        if not 0.0 < self.threshold < 1.0:
            raise ClassifierError(f"leg classifier threshold {threshold!r} is not in (0, 1)")

    @classmethod
    def load(cls, path: str | Path | None = None) -> LegClassifier:
        path = Path(path) if path is not None else bundled_classifier()
        try:
            with np.load(path, allow_pickle=False) as f:
                names = tuple(str(s) for s in f["features"])
                if names != FEATURE_NAMES:
                    raise ClassifierError(f"{path}: trained on other features {names}")
                count = sum(1 for key in f.files if key.startswith("w"))
                layers = [(f[f"w{i}"], f[f"b{i}"]) for i in range(count)]
                provenance = json.loads(str(f["provenance"]))
                return cls(f["mean"], f["scale"], layers, float(f["threshold"]), provenance)
        except ClassifierError:
            raise
        except (OSError, KeyError, ValueError) as exc:
            raise ClassifierError(f"{path}: not a leg classifier file ({exc})") from None

    def save(self, path: str | Path) -> None:
        arrays = {f"w{i}": w for i, (w, _) in enumerate(self.layers)}
        arrays |= {f"b{i}": b for i, (_, b) in enumerate(self.layers)}
        np.savez(
            path,
            features=np.array(FEATURE_NAMES),
            mean=self.mean,
            scale=self.scale,
            threshold=np.float64(self.threshold),
            provenance=np.array(json.dumps(self.provenance, sort_keys=True)),
            **arrays,
        )

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """Leg probability [k] of each feature row [k, F]."""
        h = (np.asarray(features, np.float32) - self.mean) / self.scale
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            h = h @ w + b
            if i < last:
                np.maximum(h, 0.0, out=h)
        return 1.0 / (1.0 + np.exp(-np.clip(h[:, 0], -30.0, 30.0)))
