"""The bundled leg classifier on real scans it was not trained on (real/laser/legs/extract.bag:
30 annotated scans of the held-out positive bag, 30 held-out negative scans), and `sli-track`
on that bag."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from sli.drivers.recording import RecordingWriter
from sli.perception.classifier import ClassifierError, LegClassifier, load_classifier
from sli.perception.detector import LegDetector
from sli.train.leg_data import read_negative_bag, read_positive_bag
from sli.train.legs import evaluate_real

TRACK = (sys.executable, "-m", "sli.perception.track_cli")


@pytest.fixture(scope="module")
def extract(real_data: Path) -> Path:
    return real_data / "laser" / "legs" / "extract.bag"


def test_held_out_real_scans_recall_and_false_legs(extract):
    positive = read_positive_bag(extract)
    negative = read_negative_bag(extract)["/right_scan"]
    figures = evaluate_real(LegDetector(), positive, negative)
    print("held-out extract:", figures)
    assert figures["positive_scans"] == 30 and figures["negative_scans"] == 30
    assert figures["annotated_legs"] > 30
    # Bounds below what the bundled model for real lasers measures on this extract: 0.32 recall
    # (13 of 41 legs) at no false leg. The whole held-out set (385 legs, 392 negative scans) gives
    # 0.63 and 0.20, short of the 0.9 recall target (docs/perception.md); a broken pipeline gives
    # ~0 recall, or, with the threshold of a broken rule, several false legs per scan.
    assert figures["recall"] >= 0.2
    assert figures["false_legs_per_scan"] <= 0.5


def test_the_classifier_for_real_lasers_finds_more_real_legs_than_the_simulators(extract):
    positive = read_positive_bag(extract)
    negative = read_negative_bag(extract)["/right_scan"]
    real, sim = (
        evaluate_real(LegDetector(load_classifier(d)), positive, negative) for d in ("real", "sim")
    )
    print("extract, real / sim classifier:", real, sim)
    # Measured: 13 / 41 legs at no false leg against 5 / 41 at 0.07 per scan.
    assert real["recall"] > sim["recall"]
    assert real["false_legs_per_scan"] <= sim["false_legs_per_scan"] + 0.1


def test_a_file_that_is_not_a_classifier_is_refused(tmp_path):
    bad = tmp_path / "legs.onnx"
    bad.write_bytes(b"not onnx")
    with pytest.raises(ClassifierError, match="not a leg classifier"):
        LegClassifier.load(bad)


def test_sli_track_writes_one_json_line_per_scan(extract):
    out = subprocess.run(
        [*TRACK, str(extract), "--topic", "/training_scan"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(lines) == 30
    assert all(set(line) == {"t", "legs", "people"} for line in lines)
    assert sum(len(line["legs"]) for line in lines) >= 10  # 17 with the bundled real classifier
    assert lines[1]["t"] > lines[0]["t"]
    people = [p for line in lines for p in line["people"]]
    assert people and set(people[0]) == {"id", "x", "y", "vx", "vy"}


def test_sli_track_summary_counts_scans(extract):
    out = subprocess.run(
        [*TRACK, str(extract), "--topic", "/right_scan", "--summary"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["scans"] == 30 and summary["scans_with_odometry"] == 0
    assert summary["dropped_clusters"] == 0 and "median" in summary["scan_ms"]


def test_sli_track_names_the_topics_when_it_must_choose_or_finds_none(extract, tmp_path):
    out = subprocess.run([*TRACK, str(extract)], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "/right_scan, /training_scan" in out.stderr
    no_scan = tmp_path / "odom_only.mcap"
    writer = RecordingWriter(no_scan)
    writer.write("/sli/events", 1, b'{"kind": "test"}')
    writer.close()
    out = subprocess.run([*TRACK, str(no_scan)], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.count("\n") == 1 and "(it has /sli/events)" in out.stderr
    out = subprocess.run([*TRACK, str(tmp_path / "missing.bag")], capture_output=True, text=True)
    assert out.returncode == 2 and "no such file" in out.stderr
