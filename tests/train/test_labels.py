"""SLI label files: format round trip, class balance, review images and decisions, the CLI."""

from __future__ import annotations

import numpy as np
import pytest

from sli.train.arrays import DataError
from sli.train.cli import main
from sli.train.labels import (
    HUMAN,
    SOURCES,
    apply_decisions,
    class_balance,
    load_labels,
    read_decisions,
    render_situation,
    save_labels,
)


def make_labels(n: int = 6) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    ped = np.zeros((n, 3, 48, 48), np.float16)
    ped[:, 0, 10:15, 20:25] = 1.0
    ped[:, 1, 10:15, 20:25] = -0.7
    return {
        "ped_map": ped,
        "sensor_map": np.full((n, 48, 48), 100, np.uint8),
        "command": rng.uniform(0, 0.6, (n, 2)).astype(np.float32),
        "label": np.array([1, 0] * (n // 2), np.int8),
        "source": np.array([SOURCES.index("prevents_freeze"), 1] * (n // 2), np.int8),
        "scenario": np.array([0, 1] * (n // 2), np.int8),
        "seed": np.arange(n, dtype=np.int64),
        "step": np.zeros(n, np.int32),
    }


def test_round_trip_and_balance(tmp_path):
    path = tmp_path / "labels.npz"
    save_labels(path, make_labels())
    loaded = load_labels(path)
    assert np.array_equal(loaded["label"], [1, 0, 1, 0, 1, 0])
    balance = class_balance(loaded)
    assert balance["beep"] == 3 and balance["no_beep"] == 3
    assert balance["random_beep"] == 3 and balance["circular_beep"] == 0
    assert not list(tmp_path.glob(".*tmp*")), "no temporary file is left behind"


def test_bad_files_are_refused(tmp_path):
    bad = make_labels()
    bad["label"][0] = 3
    save_labels(tmp_path / "bad.npz", bad)
    with pytest.raises(DataError, match="labels must be 0"):
        load_labels(tmp_path / "bad.npz")
    missing = make_labels()
    del missing["command"]
    save_labels(tmp_path / "missing.npz", missing)
    with pytest.raises(DataError, match="missing column 'command'"):
        load_labels(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(DataError, match="not a data file"):
        load_labels(tmp_path / "junk.npz")


def test_render_shows_pedestrians_and_command():
    img = render_situation(make_labels(), 0)
    assert img.shape == (384, 384, 3)
    red = (img[..., 2] > 150) & (img[..., 1] < 100)
    assert red.any(), "the pedestrian is drawn"
    green = (img[..., 1] > 150) & (img[..., 0] < 60) & (img[..., 2] < 60)
    assert green[:192].any() and not green[200:].any(), "the command arrow points ahead"


def test_decisions_apply_and_bad_rows(tmp_path):
    csv = tmp_path / "d.csv"
    csv.write_text("index,label\n0,0\n1,1\n\n")
    decisions = read_decisions(csv, 6)
    updated, changed = apply_decisions(make_labels(), decisions)
    assert changed == 2 and updated["label"][0] == 0 and updated["label"][1] == 1
    assert updated["source"][0] == HUMAN and updated["source"][2] != HUMAN
    csv.write_text("index,label\n9,1\n")
    with pytest.raises(DataError, match=r"d.csv:2: index 9 out of range"):
        read_decisions(csv, 6)
    csv.write_text("index,label\n1,yes\n")
    with pytest.raises(DataError, match="expected 'index,label' integers"):
        read_decisions(csv, 6)


def test_label_cli_render_edit_apply(tmp_path, capsys):
    path = tmp_path / "labels.npz"
    save_labels(path, make_labels())
    review = tmp_path / "review"
    assert main(["label", "render", str(path), "--out", str(review), "--only", "beep"]) == 0
    assert sorted(p.name for p in review.glob("*.png")) == [
        "000000.png",
        "000002.png",
        "000004.png",
    ]
    rows = (review / "decisions.csv").read_text().splitlines()
    assert rows == ["index,label", "0,1", "2,1", "4,1"]
    (review / "decisions.csv").write_text("index,label\n0,1\n2,0\n4,1\n")
    out = tmp_path / "reviewed.npz"
    assert main(["label", "apply", str(path), str(review / "decisions.csv"), "-o", str(out)]) == 0
    assert "1 labels changed" in capsys.readouterr().out
    assert load_labels(out)["label"][2] == 0
    assert main(["label", "stats", str(out)]) == 0
    assert '"beep": 2' in capsys.readouterr().out


def test_label_cli_errors_exit_2(tmp_path, capsys):
    assert main(["label", "stats", str(tmp_path / "none.npz")]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("sli-train: error:") and "no such file" in err and len(err.splitlines()) == 1
    )
