"""`sli-eval` end to end, in a separate process like a user runs it."""

import json
import subprocess
import sys

import pytest

from sli.sim.metrics import AGGREGATE_KEYS
from sli.sim.world import OUTCOMES

FAST = ["--set", "max_steps=40"]


def sli_eval(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "sli.train.eval_cli", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


def test_end_to_end_table_json_and_workers(tmp_path):
    one, two = tmp_path / "one.json", tmp_path / "two.json"
    args = ["--planner", "expert", "--interaction", "fd:1.0", "--scenario", "circular"]
    args += ["--episodes", "6", "--seed", "7", *FAST]
    first = sli_eval(*args, "--json", str(one), "--workers", "1")
    assert first.returncode == 0, first.stderr
    header = first.stdout.splitlines()[0].split()
    assert header[:5] == ["Scenario", "Planner", "Method", "Episodes", "Success"]
    assert "planner: expert" in first.stdout
    assert "circular" in first.stdout and "FD(1)" in first.stdout
    second = sli_eval(*args, "--json", str(two), "--workers", "2")
    assert second.returncode == 0, second.stderr

    doc = json.loads(one.read_text())
    agg = doc["aggregate"]
    assert tuple(agg) == AGGREGATE_KEYS and agg["episodes"] == 6
    for key in ("success", "ped_collision", "obs_collision", "timeout", "beep"):
        assert 0.0 <= agg[key] <= 1.0
    total = agg["success"] + agg["ped_collision"] + agg["obs_collision"] + agg["timeout"]
    assert total == pytest.approx(1.0)
    assert [e["seed"] for e in doc["episodes"]] == list(range(7, 13))
    assert [e["index"] for e in doc["episodes"]] == list(range(6))
    assert all(e["outcome"] in OUTCOMES for e in doc["episodes"])
    assert doc["config"]["interaction"] == "fd:1.0" and doc["config"]["params"]["max_steps"] == 40
    # The number of workers changes nothing but the config line that records it.
    other = json.loads(two.read_text())
    assert other["episodes"] == doc["episodes"] and other["aggregate"] == agg


def test_render_and_animation(tmp_path):
    png, gif = tmp_path / "ep.png", tmp_path / "ep.gif"
    out = sli_eval(
        "--episodes",
        "2",
        "--render",
        str(png),
        "--animate",
        str(gif),
        "--render-episode",
        "1",
        *FAST,
    )
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_replay_scenario_on_real_trajectories(real_data, tmp_path):
    path = real_data / "pedestrians" / "biwi_eth.txt"
    out = sli_eval(
        "--scenario",
        "replay",
        "--trajectories",
        str(path),
        "--episodes",
        "2",
        "--json",
        str(tmp_path / "r.json"),
        *FAST,
    )
    assert out.returncode == 0, out.stderr
    assert f"replay: reactive ({path})" in out.stdout
    doc = json.loads((tmp_path / "r.json").read_text())
    assert doc["config"]["params"]["replay_trajectories"] == str(path)
    assert doc["config"]["replay_mode"] == "reactive" and doc["config"]["planner"] == "model"


def test_reactive_replay_lets_a_beep_change_real_crowd_episodes(real_data, tmp_path):
    """In exact replay nobody reacts, so beeping changes nothing; in reactive replay it does."""
    path = real_data / "pedestrians" / "biwi_eth.txt"
    episodes = {}
    for mode in ("exact", "reactive"):
        for rule in ("none", "fd:1.0"):
            out = tmp_path / f"{mode}-{rule}.json"
            result = sli_eval(
                "--planner", "expert", "--scenario", "replay", "--trajectories", str(path),
                "--interaction", rule, "--episodes", "6", "--json", str(out),
                "--set", f"replay_mode={mode}", "--set", "max_steps=80",
            )  # fmt: skip
            assert result.returncode == 0, result.stderr
            records = json.loads(out.read_text())["episodes"]
            episodes[mode, rule] = [(r["outcome"], r["min_ped_distance"]) for r in records]
    assert episodes["exact", "none"] == episodes["exact", "fd:1.0"]
    assert episodes["reactive", "none"] != episodes["reactive", "fd:1.0"]


@pytest.mark.parametrize(
    "args,message",
    [
        (["--interaction", "fd:x"], "interaction parameters must be numbers"),
        (["--interaction", "sli:1,2"], "unknown interaction"),
        (["--planner", "expert", "--interaction", "sli"], "needs a learned model"),
        (["--scenario", "maze"], "invalid choice"),
        (["--episodes", "0"], "argument --episodes: expected an integer in [1, "),
        (["--set", "ped_radius=-1"], "ped_radius must be > 0"),
        (["--set", "wings=2"], "unknown sim parameter"),
        (["--scenario", "replay"], "needs a trajectory file"),
        (["--trajectories", "x.txt"], "only applies to --scenario replay"),
        (["--scenario", "replay", "--trajectories", "missing.txt"], "cannot read trajectory"),
        (["--render", "out.jpg"], "must end in .png"),
        (["--json", "no/such/dir/out.json"], "does not exist"),
        (["--workers", "0"], "argument --workers: expected an integer in [1, "),
        (["--beep-duration", "0"], "argument --beep-duration: expected a number in (0, 10] s"),
        (["--beep-interval", "nan"], "argument --beep-interval: expected a number in [0, 60] s"),
        (["--beep-threshold", "0.05"], "hysteresis"),
        (["--plot", "f.png"], "--plot draws a --table"),
        (["--table", "--plot", "f.jpg"], "must end in .png"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    out = (
        sli_eval(*args, "--json", str(tmp_path / "o.json"), cwd=tmp_path)
        if "--json" not in args
        else sli_eval(*args, cwd=tmp_path)
    )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sli-eval: error: ")
    assert message in lines[0]
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "o.json").exists()


def test_bad_trajectory_file_contents(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("780 1 8.46\n")
    out = sli_eval("--scenario", "replay", "--trajectories", str(bad), "--episodes", "1")
    assert out.returncode == 2 and f"{bad}, line 1: expected 4 columns" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    bad.write_text("780 1 8.46 1.0\n790 1 8.46 inf\n")
    out = sli_eval("--scenario", "replay", "--trajectories", str(bad), "--episodes", "1")
    assert out.returncode == 2 and f"{bad}, line 2: non-finite" in out.stderr
    bad.write_text("780 1 8.46 1.0\n790 1 8.5 1.0\n")
    out = sli_eval("--scenario", "replay", "--trajectories", str(bad), "--episodes", "1")
    assert out.returncode == 2 and f"{bad}, line 2 (its last)" in out.stderr


def test_expert_path_does_not_import_torch():
    code = (
        "import sys\n"
        "from sli.train.eval_cli import main\n"
        "assert main(['--planner', 'expert', '--episodes', '1', '--set', 'max_steps=10']) == 0\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
