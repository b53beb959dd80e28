"""The leg classifier file: trees trained by `sli-train legs`'s fit, written with their metadata,
read back by the runtime's loader to the same scores, and files it cannot use refused in one
line."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import onnx
import pytest

from sli.perception.classifier import (
    FEATURES_KEY,
    ClassifierError,
    LegClassifier,
    bundled_classifier,
    load_classifier,
)
from sli.perception.features import FEATURE_NAMES
from sli.train.legs import fit_classifier, save_classifier

WIDTH = FEATURE_NAMES.index("width")


@pytest.fixture(scope="module")
def data() -> tuple[np.ndarray, np.ndarray]:
    """Feature rows whose label is "narrower than 0.2 m", plus noise in every other column."""
    rng = np.random.default_rng(0)
    features = rng.normal(size=(600, len(FEATURE_NAMES))).astype(np.float32)
    features[:, WIDTH] = rng.uniform(0.0, 0.4, 600)
    return features, (features[:, WIDTH] < 0.2).astype(float)


@pytest.fixture(scope="module")
def trained(data) -> LegClassifier:
    features, labels = data
    return fit_classifier(features, labels, np.ones(len(labels)), seed=0, iterations=20)


def test_the_trees_learn_the_rule_and_survive_the_file(trained, data, tmp_path):
    features, labels = data
    scores = trained.probabilities(features)
    assert ((scores >= 0.5) == labels.astype(bool)).mean() > 0.97
    trained.threshold, trained.provenance = 0.7, {"seed": 0}
    path = tmp_path / "legs.onnx"
    save_classifier(trained, path)
    loaded = LegClassifier.load(path)
    assert loaded.threshold == 0.7 and loaded.provenance == {"seed": 0}
    np.testing.assert_array_equal(loaded.probabilities(features), scores)
    assert loaded.probabilities(np.zeros((0, len(FEATURE_NAMES)))).shape == (0,)
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind


def _rewritten(trained: LegClassifier, path, edit) -> None:
    save_classifier(trained, path)
    model = onnx.load(path)
    edit(model)
    onnx.save(model, path)


def _metadata(model: onnx.ModelProto) -> dict:
    return {p.key: p for p in model.metadata_props}


def test_a_file_of_other_features_is_refused_in_one_line(trained, tmp_path):
    path = tmp_path / "old.onnx"
    old = json.dumps(list(FEATURE_NAMES[:14]))  # the features before the beam counts
    _rewritten(trained, path, lambda m: setattr(_metadata(m)[FEATURES_KEY], "value", old))
    with pytest.raises(ClassifierError, match="trained on other features") as exc:
        LegClassifier.load(path)
    assert "\n" not in str(exc.value)


def test_a_model_without_the_metadata_is_refused(trained, tmp_path):
    path = tmp_path / "bare.onnx"
    _rewritten(trained, path, lambda m: m.metadata_props.pop())
    with pytest.raises(ClassifierError, match="not a leg classifier file"):
        LegClassifier.load(path)


def test_a_model_of_another_input_width_is_refused(data, tmp_path):
    features, labels = data
    narrow = fit_classifier(features, labels, np.ones(len(labels)), seed=0, iterations=2)
    path = tmp_path / "narrow.onnx"

    def drop_a_column(model: onnx.ModelProto) -> None:
        model.graph.input[0].type.tensor_type.shape.dim[1].dim_value = len(FEATURE_NAMES) - 1

    _rewritten(narrow, path, drop_a_column)
    with pytest.raises(ClassifierError, match=f"does not take \\[k, {len(FEATURE_NAMES)}\\]"):
        LegClassifier.load(path)


def test_a_threshold_outside_zero_one_is_refused(trained):
    with pytest.raises(ClassifierError, match="not in \\(0, 1\\)"):
        LegClassifier(trained.model, 1.0)


def test_a_missing_file_is_refused_by_name(tmp_path):
    with pytest.raises(ClassifierError, match=r"nothing\.onnx: cannot read it"):
        LegClassifier.load(tmp_path / "nothing.onnx")


@pytest.mark.parametrize("domain", ["real", "sim"])
def test_each_bundled_classifier_says_what_it_was_trained_on(domain):
    bundled = load_classifier(domain)
    assert bundled.provenance["domain"] == domain
    assert bundled.provenance["command"] == f"sli-train legs --domain {domain} --seed 0"
    # The classifier for real lasers never saw a simulated leg; the simulator's did.
    assert (bundled.provenance["training"]["sim_leg_clusters"] > 0) == (domain == "sim")
    held = bundled.provenance["held_out"]
    assert held["annotated_legs"] > 0 and 0.0 < held["recall"] <= 1.0
    assert bundled.provenance["threshold_rule"].startswith("out-of-fold")
    assert load_classifier(str(bundled_classifier(domain))).model == bundled.model


def test_copies_and_pickles_score_like_the_original(trained, data):
    features, _ = data
    expected = trained.probabilities(features)
    for twin in (copy.deepcopy(trained), pickle.loads(pickle.dumps(trained))):
        np.testing.assert_array_equal(twin.probabilities(features), expected)
        assert twin.threshold == trained.threshold and twin.model == trained.model
