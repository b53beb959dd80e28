"""The leg classifier: gradient-boosted trees over cluster features, as an ONNX model that
onnxruntime runs (its TreeEnsembleClassifier operator).

The file (`.onnx`) takes a float32 input [k, F] of `sli.perception.features` rows and has an
output `probabilities` [k, 2] (not leg, leg). Its metadata holds the feature names it was
trained on (`sli.leg_features`, a JSON list), the decision threshold (`sli.leg_threshold`) and a
JSON provenance string (`sli.leg_provenance`).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np
import onnxruntime as ort

from sli.perception.features import FEATURE_NAMES

FEATURES_KEY = "sli.leg_features"
THRESHOLD_KEY = "sli.leg_threshold"
PROVENANCE_KEY = "sli.leg_provenance"
OUTPUT = "probabilities"
_OUTPUTS = [OUTPUT]


class ClassifierError(ValueError):
    """A classifier file that cannot be used; one line for users."""


class LegScorer(Protocol):
    """What the detector needs: a leg probability per feature row and the threshold."""

    threshold: float

    def probabilities(self, features: np.ndarray) -> np.ndarray: ...


# The bundled classifiers, by the lasers they are for: "real" was trained on the real annotated
# scans alone, "sim" on those and the simulator's legs (docs/perception.md says why two).
BUNDLED = {"real": "legs.onnx", "sim": "legs_sim.onnx"}


def bundled_classifier(domain: str = "real") -> Path:
    return Path(str(resources.files("sli.perception") / "models" / BUNDLED[domain]))


def _session(model: bytes) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1  # tens of clusters per scan: a thread pool only adds wakeups
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    return ort.InferenceSession(model, options, providers=["CPUExecutionProvider"])


class LegClassifier:
    def __init__(self, model: bytes, threshold: float, provenance: dict | None = None) -> None:
        if not 0.0 < threshold < 1.0:
            raise ClassifierError(f"leg classifier threshold {threshold!r} is not in (0, 1)")
        self.model = model
        self.threshold = float(threshold)
        self.provenance = provenance or {}
        self._session = _session(model)
        inputs = self._session.get_inputs()
        width = inputs[0].shape[-1] if len(inputs) == 1 and len(inputs[0].shape) == 2 else None
        if width != len(FEATURE_NAMES) or inputs[0].type != "tensor(float)":
            raise ClassifierError(
                f"leg classifier input {[(i.type, i.shape) for i in inputs]} does not take "
                f"[k, {len(FEATURE_NAMES)}] float features"
            )
        if OUTPUT not in {o.name for o in self._session.get_outputs()}:
            raise ClassifierError(f"leg classifier has no output {OUTPUT!r}")
        self._input = inputs[0].name
        # Built once: `run` otherwise makes default run options on every call (a tenth of the
        # call on a scan's dozen rows).
        self._run_options = ort.RunOptions()

    @classmethod
    def load(cls, path: str | Path) -> LegClassifier:
        path = Path(path)
        try:
            model = path.read_bytes()
            meta = _session(model).get_modelmeta().custom_metadata_map
        except OSError as exc:
            raise ClassifierError(f"{path}: cannot read it ({exc.strerror})") from None
        except Exception as exc:  # onnxruntime raises several unrelated types for bad files
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise ClassifierError(f"{path}: not a leg classifier file ({first})") from None
        try:
            names = tuple(json.loads(meta[FEATURES_KEY]))
            threshold = float(meta[THRESHOLD_KEY])
            provenance = json.loads(meta[PROVENANCE_KEY])
        except (KeyError, ValueError, TypeError) as exc:
            raise ClassifierError(f"{path}: not a leg classifier file (metadata {exc})") from None
        if names != FEATURE_NAMES:
            raise ClassifierError(f"{path}: trained on other features {names}")
        try:
            return cls(model, threshold, provenance)
        except ClassifierError as exc:
            raise ClassifierError(f"{path}: {exc}") from None

    # A world that is copied (counterfactual rollouts) or sent to a worker process carries its
    # tracker's classifier: copies share the session, which only runs; pickles rebuild it.
    def __deepcopy__(self, memo: dict) -> LegClassifier:
        twin = object.__new__(LegClassifier)
        twin.__dict__.update(self.__dict__, provenance=dict(self.provenance))
        return twin

    def __getstate__(self) -> dict:
        return {"model": self.model, "threshold": self.threshold, "provenance": self.provenance}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["model"], state["threshold"], state["provenance"])

    def metadata(self) -> dict[str, str]:
        """The metadata a saved file carries (the writer stores it in the ONNX model)."""
        return {
            FEATURES_KEY: json.dumps(list(FEATURE_NAMES)),
            THRESHOLD_KEY: repr(self.threshold),
            PROVENANCE_KEY: json.dumps(self.provenance, sort_keys=True),
        }

    def probabilities(self, features: np.ndarray) -> np.ndarray:
        """Leg probability [k] of each feature row [k, F]."""
        rows = np.ascontiguousarray(features, np.float32)
        if not len(rows):  # a scan without clusters: no call into onnxruntime
            return np.zeros(0, np.float32)
        (out,) = self._session.run(_OUTPUTS, {self._input: rows}, self._run_options)
        return out[:, 1]


def load_classifier(choice: str) -> LegClassifier:
    """A bundled classifier by its name in BUNDLED, or a classifier file."""
    return LegClassifier.load(bundled_classifier(choice) if choice in BUNDLED else Path(choice))
