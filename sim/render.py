"""Pictures of episodes, in the style of the paper's Fig. 4, with OpenCV.

`render_png(trace, path)`: the robot's trajectory as dots shading from light to dark blue with
time, a blue circle of the beep radius wherever it beeped, each pedestrian's path in its own
colour with a star on every goal it walked to, obstacles in grey, the robot's goal as a red star.
`render_animation(trace, path)`: the same scene moving, as a GIF or an MP4 (by the suffix).
Files are written to a temporary name and moved into place, so a failed write leaves nothing.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from sli.sim.trace import EpisodeTrace

ANIMATION_SUFFIXES = (".gif", ".mp4")
_WHITE = (255, 255, 255)
_GRID = (235, 235, 235)
_OBSTACLE = (90, 90, 90)
_BEEP = (200, 120, 30)  # BGR blue
_GOAL = (40, 40, 220)  # BGR red
_TEXT = (30, 30, 30)


class _Canvas:
    """Metres to pixels: x to the right, y up, `scale` pixels per metre."""

    def __init__(self, trace: EpisodeTrace, scale: float, margin: float = 1.0):
        points = [np.asarray(trace.robot)[:, :2], trace.goal[None, :2]]
        for pos, act, goal in zip(trace.ped_pos, trace.ped_active, trace.ped_goal, strict=True):
            points += [pos[act], goal[act]]
        obs = trace.obstacles
        for c in obs.circles:
            points.append(np.array([c[:2] - c[2], c[:2] + c[2]]))
        points.append(obs.segments.reshape(-1, 2))
        allp = np.concatenate([p.reshape(-1, 2) for p in points if len(p)])
        self.low = allp.min(axis=0) - margin
        high = allp.max(axis=0) + margin
        self.scale = scale
        self.size = np.ceil((high - self.low) * scale).astype(int)
        self.high_y = high[1]

    def px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64)
        col = (xy[..., 0] - self.low[0]) * self.scale
        row = (self.high_y - xy[..., 1]) * self.scale
        return np.stack([col, row], axis=-1).round().astype(np.int32)

    def length(self, metres: float) -> int:
        return max(1, round(metres * self.scale))

    def blank(self) -> np.ndarray:
        img = np.full((self.size[1], self.size[0], 3), _WHITE, np.uint8)
        for x in np.arange(np.ceil(self.low[0]), self.low[0] + self.size[0] / self.scale):
            c = self.px(np.array([x, 0.0]))[0]
            cv2.line(img, (int(c), 0), (int(c), img.shape[0]), _GRID, 1)
        for y in np.arange(np.ceil(self.high_y - self.size[1] / self.scale), self.high_y):
            r = self.px(np.array([0.0, y]))[1]
            cv2.line(img, (0, int(r)), (img.shape[1], int(r)), _GRID, 1)
        return img


def _ped_colours(n: int) -> list[tuple[int, int, int]]:
    hues = (np.arange(max(n, 1)) * 180 // max(n, 1)).astype(np.uint8)
    hsv = np.stack([hues, np.full_like(hues, 200), np.full_like(hues, 210)], axis=1)[None]
    bgr = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0]
    return [tuple(int(v) for v in c) for c in bgr]


def _draw_obstacles(img: np.ndarray, cv: _Canvas, trace: EpisodeTrace) -> None:
    obs = trace.obstacles
    for c in obs.circles:
        cv2.circle(img, tuple(cv.px(c[:2])), cv.length(c[2]), _OBSTACLE, -1, cv2.LINE_AA)
    for corners in obs.box_corners:
        cv2.fillPoly(img, [cv.px(corners)], _OBSTACLE, cv2.LINE_AA)
    for wall in obs.walls:
        a, b = cv.px(wall[:2]), cv.px(wall[2:])
        cv2.line(img, tuple(a), tuple(b), _OBSTACLE, max(2, cv.length(0.05)), cv2.LINE_AA)


def _star(img: np.ndarray, centre: np.ndarray, colour, size: int) -> None:
    cv2.drawMarker(img, tuple(int(v) for v in centre), colour, cv2.MARKER_STAR, size, 2)


def _caption(img: np.ndarray, trace: EpisodeTrace, extra: str = "") -> None:
    steps = max(len(trace) - 1, 1)
    beep = sum(trace.beeps) / steps
    text = f"{trace.scenario} seed {trace.seed}  {trace.outcome or 'running'}  beep {beep:.2f}"
    cv2.putText(img, text + extra, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, _TEXT, 1, cv2.LINE_AA)


def draw_episode(trace: EpisodeTrace, scale: float = 60.0) -> np.ndarray:
    """The whole episode in one BGR image."""
    cv = _Canvas(trace, scale)
    img = cv.blank()
    _draw_obstacles(img, cv, trace)
    pos = np.asarray(trace.ped_pos)
    active = np.asarray(trace.ped_active)
    goals = np.asarray(trace.ped_goal)
    colours = _ped_colours(pos.shape[1])
    for i, colour in enumerate(colours[: pos.shape[1]]):
        steps = np.flatnonzero(active[:, i])
        if len(steps) == 0:
            continue
        # Break the path where the pedestrian was absent (replayed data).
        for run in np.split(steps, np.flatnonzero(np.diff(steps) > 1) + 1):
            cv2.polylines(img, [cv.px(pos[run, i])], False, colour, 2, cv2.LINE_AA)
        for g in np.unique(goals[steps, i].round(3), axis=0):
            _star(img, cv.px(g), colour, cv.length(0.35))
        cv2.circle(img, tuple(cv.px(pos[steps[-1], i])), cv.length(trace.ped_radius), colour, 1)
    robot = np.asarray(trace.robot)
    n = len(robot)
    for k in range(n):
        shade = k / max(n - 1, 1)
        colour = (255, int(220 - 170 * shade), int(200 - 190 * shade))  # light to dark blue
        if trace.beeps[k]:
            cv2.circle(img, tuple(cv.px(robot[k, :2])), cv.length(trace.beep_radius), _BEEP, 1)
        cv2.circle(img, tuple(cv.px(robot[k, :2])), cv.length(0.05), colour, -1, cv2.LINE_AA)
    cv2.circle(img, tuple(cv.px(robot[-1, :2])), cv.length(trace.robot_radius), (0, 0, 0), 2)
    _star(img, cv.px(trace.goal[:2]), _GOAL, cv.length(0.5))
    _caption(img, trace)
    return img


def animation_frames(trace: EpisodeTrace, scale: float = 40.0, tail: int = 20) -> list:
    """One BGR frame per recorded step: bodies where they were, with short trails."""
    cv = _Canvas(trace, scale)
    background = cv.blank()
    _draw_obstacles(background, cv, trace)
    _star(background, cv.px(trace.goal[:2]), _GOAL, cv.length(0.5))
    pos, active = np.asarray(trace.ped_pos), np.asarray(trace.ped_active)
    robot = np.asarray(trace.robot)
    colours = _ped_colours(pos.shape[1])
    frames = []
    for k in range(len(trace)):
        img = background.copy()
        lo = max(0, k - tail)
        for i in np.flatnonzero(active[k]):
            trail = [s for s in range(lo, k + 1) if active[s, i]]
            cv2.polylines(img, [cv.px(pos[trail, i])], False, colours[i], 1, cv2.LINE_AA)
            cv2.circle(img, tuple(cv.px(pos[k, i])), cv.length(trace.ped_radius), colours[i], 2)
        cv2.polylines(img, [cv.px(robot[lo : k + 1, :2])], False, (255, 150, 60), 1, cv2.LINE_AA)
        centre = cv.px(robot[k, :2])
        heading = robot[k, :2] + trace.robot_radius * np.array(
            [np.cos(robot[k, 2]), np.sin(robot[k, 2])]
        )
        cv2.circle(img, tuple(centre), cv.length(trace.robot_radius), (0, 0, 0), -1, cv2.LINE_AA)
        cv2.line(img, tuple(centre), tuple(cv.px(heading)), _WHITE, 2, cv2.LINE_AA)
        if trace.beeps[k]:
            cv2.circle(img, tuple(centre), cv.length(trace.beep_radius), _BEEP, 2, cv2.LINE_AA)
        _caption(img, trace, f"  t={k * trace.control_period:.1f}s")
        frames.append(img)
    return frames


def render_png(trace: EpisodeTrace, path: str | os.PathLike, scale: float = 60.0) -> None:
    """Write the episode picture as a PNG."""
    ok, data = cv2.imencode(".png", draw_episode(trace, scale))
    if not ok:
        raise ValueError(f"could not encode a PNG for {path}")
    write_atomic(Path(path), data.tobytes())


def render_animation(trace: EpisodeTrace, path: str | os.PathLike, scale: float = 40.0) -> None:
    """Write the episode as an animation: .gif or .mp4 (by the suffix)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ANIMATION_SUFFIXES:
        raise ValueError(f"animation {path}: the name must end in .gif or .mp4")
    frames = animation_frames(trace, scale)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{suffix}")
    try:
        if suffix == ".gif":
            anim = cv2.Animation()
            anim.frames = frames
            anim.durations = [round(1000 * trace.control_period)] * len(frames)
            ok = cv2.imwriteanimation(str(tmp), anim)
        else:
            h, w = frames[0].shape[:2]
            fps = 1.0 / trace.control_period
            writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
            ok = writer.isOpened()
            for frame in frames if ok else []:
                writer.write(frame)
            writer.release()
        if not ok or not tmp.exists():
            raise ValueError(f"could not write the animation {path}")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` through a temporary file, so a failed write leaves nothing behind."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise ValueError(f"cannot write {path}: {exc.strerror}") from None
    finally:
        tmp.unlink(missing_ok=True)
