"""Episode pictures (PNG, Fig. 4 style) and animations (GIF, MP4)."""

import cv2
import numpy as np
import pytest

from sli.sim.params import SimParams
from sli.sim.render import draw_episode, render_animation, render_png
from sli.train.evaluate import ExpertPolicy, trace_episode

SHORT = SimParams(max_steps=30)


@pytest.fixture(scope="module")
def trace():
    _, trace = trace_episode("random", 1, SHORT, ExpertPolicy(), "fd:1.5")
    return trace


def test_png_shows_the_episode(tmp_path, trace):
    path = tmp_path / "episode.png"
    render_png(trace, path)
    img = cv2.imread(str(path))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 200
    assert np.array_equal(img, draw_episode(trace))
    # Robot trajectory in blue, beep circles, obstacles in grey: all three colours present.
    blue = (img[..., 0] > 200) & (img[..., 2] < 120)
    grey = np.all(img == (90, 90, 90), axis=-1)
    assert blue.sum() > 50 and grey.sum() > 500
    assert len(trace) == 31 and any(trace.beeps)


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_animation_files(tmp_path, trace, suffix):
    path = tmp_path / f"episode{suffix}"
    render_animation(trace, path)
    assert path.stat().st_size > 1000
    if suffix == ".gif":
        ok, frames = cv2.imreadmulti(str(path))
        assert ok and len(frames) == len(trace)
    else:
        cap = cv2.VideoCapture(str(path))
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(trace)
        cap.release()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind


def test_bad_animation_name_writes_nothing(tmp_path, trace):
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        render_animation(trace, tmp_path / "episode.avi")
    with pytest.raises(ValueError, match="cannot write"):
        render_png(trace, tmp_path / "missing" / "episode.png")
    assert list(tmp_path.iterdir()) == []
