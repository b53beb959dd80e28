"""`--pedestrians laser` in the simulator: the tracks match the simulated pedestrians, the
runtime records them, and sli-eval runs the policy on them."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sli.drivers import recording_ros2
from sli.drivers.laser_pedestrians import WorldLaserTracks
from sli.drivers.recording_reader import RecordedMessage, RecordingReader
from sli.sim.scenarios import make_world
from sli.train.evaluate import ExpertPolicy, run_episode


def test_laser_tracks_find_the_walking_pedestrians_near_the_robot():
    world = make_world("random", 3)
    world.track_source = WorldLaserTracks(3)
    planner = ExpertPolicy()
    seen = matched = 0
    while not world.done:
        world.step(*planner(world)[:2])
        _, _, pos, _ = world.tracks()
        act = world.ped_active
        gt = world.ped_pos[act][np.hypot(*(world.ped_pos[act] - world.robot[:2]).T) < 3.0]
        seen += len(gt)
        if len(pos) and len(gt):
            d = np.hypot(*(gt[:, None] - pos[None]).transpose(2, 0, 1))
            matched += int((d.min(1) < 0.3).sum())
    recall = matched / seen
    print(f"pedestrians within 3 m tracked within 0.3 m: {recall:.3f} of {seen}")
    assert seen > 50 and recall >= 0.6  # not all are in line of sight: it measures ~0.8


def test_a_world_with_a_laser_source_copies_its_tracker():
    world = make_world("random", 0)
    world.track_source = WorldLaserTracks(0)
    world.step(0.2, 0.0)
    world.tracks()
    other = world.copy()
    assert other.track_source is not world.track_source
    assert other.track_source.perception.stats.scans == 1


def test_sli_eval_laser_runs_the_policy_and_its_beeps_on_laser_tracks(tmp_path):
    params = make_world("random", 5).params
    laser = run_episode("random", 5, params, ExpertPolicy(), "fd:1.0", pedestrians="laser")
    assert laser.outcome  # the episode ran to an outcome on laser tracks
    with pytest.raises(ValueError, match="sim or laser"):
        run_episode("random", 5, params, ExpertPolicy(), "fd:1.0", pedestrians="radar")
    results = tmp_path / "eval.json"
    out = subprocess.run(
        [sys.executable, "-m", "sli.train.eval_cli", "--interaction", "sli", "--episodes", "2",
         "--pedestrians", "laser", "--scenario", "circular", "--json", str(results)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "circular" in out.stdout and "tracks: laser people tracker" in out.stdout
    document = json.loads(results.read_text())
    assert document["config"]["pedestrians"] == "laser" and len(document["episodes"]) == 2


def _json(message: RecordedMessage) -> dict:
    """A JSON message of either format (format 2 wraps it in a CDR std_msgs/String)."""
    data = message.data
    if message.channel.encoding == "cdr":
        data = recording_ros2.unwrap(data, message.channel.schema)
    return json.loads(data)


def test_runtime_with_laser_pedestrians_records_its_tracks(tmp_path):
    rec, stats = tmp_path / "run.mcap", tmp_path / "stats.json"
    out = subprocess.run(
        [sys.executable, "-m", "sli.runtime.cli", "--robot", "sim", "--fast", "--episodes", "2",
         "--pedestrians", "laser", "--no-telemetry", "--record", str(rec),
         "--stats-json", str(stats)],
        capture_output=True, text=True,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "laser people:" in out.stdout  # the summary line
    with RecordingReader(rec) as reader:
        records = [
            (m.log_time_ns, m.channel.topic, _json(m))
            for m in reader.messages()
            if m.channel.topic in ("/sli/tracks", "/sli/events")
        ]
    records.sort(key=lambda r: r[0])
    tracks = [data for _, topic, data in records if topic == "/sli/tracks"]
    assert len(tracks) > 50
    assert {t["source"] for t in tracks} == {"laser"} and {t["frame"] for t in tracks} == {"odom"}
    assert any(t["tracks"] for t in tracks) and any(t["legs"] for t in tracks)
    stamps = [t["tracks_stamp_ns"] for t in tracks]
    assert stamps == sorted(set(stamps))  # each scan's tracks once
    # The second episode is another world: its first tracks hold none of the first one's people.
    starts = [
        k for k, (_, topic, data) in enumerate(records) if data.get("kind") == "episode_started"
    ]
    assert len(starts) == 2
    before = [d for _, topic, d in records[: starts[1]] if topic == "/sli/tracks"]
    after = [d for _, topic, d in records[starts[1] :] if topic == "/sli/tracks"]
    assert before[-1]["tracks"] and after[0]["tracks"] == []
    perception = json.loads(stats.read_text())["perception"]
    assert perception["scans"] == perception["scan"]["count"] >= len(tracks)
    assert perception["legs"] > 0 and perception["dropped_clusters"] == 0
