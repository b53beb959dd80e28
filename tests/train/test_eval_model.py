"""`sli-eval` with learned models: the bundled model by default, the sli interaction, the
Table II layout, JSON output, and one-line refusals with exit code 2."""

from __future__ import annotations

import json

import cv2

from sli.train.eval_cli import main


def test_sli_with_the_bundled_model_writes_json(tmp_path, capsys):
    out = tmp_path / "r.json"
    argv = ["--interaction", "sli", "--scenario", "circular", "--episodes", "2", "--json", str(out)]
    assert main(argv) == 0
    assert "SLI" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["config"]["planner"] == "model" and doc["config"]["model"].endswith("default.onnx")
    assert doc["aggregate"]["episodes"] == 2 and len(doc["episodes"]) == 2


def test_table_layout(tmp_path, capsys):
    out, plot = tmp_path / "t.json", tmp_path / "frontier.png"
    argv = ["--table", "--episodes", "1", "--workers", "1", "--json", str(out), "--plot", str(plot)]
    assert main([*argv, "--set", "max_steps=20"]) == 0
    text = capsys.readouterr().out
    methods = ["Base", "FD(0.5)", "FD(0.6)", "FD(0.7)", "FD(0.8)", "FD(0.9)", "FD(1)"]
    methods += ["FDV(1, 0.3)", "FDV(1, 0.5)", "FDV(1, 0.7)", "SLI", "Expert"]
    lines = [line for line in text.splitlines() if line.startswith(("random", "circular"))]
    assert [line.split()[0] for line in lines] == ["random"] * 12 + ["circular"] * 12
    for line, method in zip(lines, methods * 2, strict=True):
        planner = "expert" if method == "Expert" else "model"
        assert line.split()[1] == planner and f" {method} " in line
    rows = json.loads(out.read_text())["table"]
    assert [r["method"] for r in rows] == methods * 2
    assert {r["planner"] for r in rows} == {"model", "expert"}
    image = cv2.imread(str(plot))
    assert image is not None and image.shape[1] > image.shape[0]  # one panel per scenario


def test_bad_model_and_bad_combinations_exit_2(tmp_path, capsys):
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not onnx")
    assert main(["--model", str(junk), "--episodes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("sli-eval: error:") and len(err.strip().splitlines()) == 1
    assert main(["--planner", "expert", "--interaction", "sli", "--episodes", "1"]) == 2
    assert main(["--planner", "expert", "--model", str(junk), "--episodes", "1"]) == 2
    assert main(["--table", "--render", str(tmp_path / "x.png"), "--episodes", "1"]) == 2
