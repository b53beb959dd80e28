"""The fixed-rate control loop: read → observe → infer → arbitrate → act → publish.

One tick per period on absolute deadlines. A tick that overruns its deadline is counted and the
loop skips ahead to the next deadline still in the future (no burst of catch-up ticks). Every
command the robot receives comes out of the safety supervisor; the supervisor sees every tick.
"""

from __future__ import annotations

import math
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from sli.drivers.base import DeviceStatus, Episodes, Odometry, Robot, Scan, Tracks
from sli.runtime.arbiter import BeepArbiter
from sli.runtime.goal import Goal, GoalError, check_goal, goal_reached
from sli.runtime.laser import LaserSettings, ScanFilter
from sli.runtime.observation import ObservationBuilder
from sli.runtime.policy import Policy
from sli.runtime.recording import RunRecorder
from sli.runtime.safety import SafeCommand, SafetySupervisor
from sli.runtime.sdnotify import SdNotifier
from sli.runtime.timing import LatencyHistogram, SampleRing

if TYPE_CHECKING:  # the laser tracker (scipy) loads only when --pedestrians laser asks for it
    from sli.drivers.laser_pedestrians import LaserPedestrians

STAGES = ("read", "observe", "infer", "arbitrate", "act", "publish")


class Clock(Protocol):
    virtual: bool

    def now_ns(self) -> int: ...

    def sleep_until(self, deadline_ns: int) -> None: ...


class Telemetry(Protocol):
    """What the loop uses of `sli.runtime.telemetry.Telemetry` (None: telemetry off)."""

    def publish_state(self, now_ns: int, **fields: Any) -> bool: ...
    def publish_scan(self, now_ns: int, scan: Scan | None) -> bool: ...
    def publish_maps(self, now_ns: int, sensor_map, ped_map, resolution: float) -> bool: ...
    def publish_tracks(self, now_ns: int, tracks: Tracks | None, legs, source: str) -> bool: ...
    def publish_stats(self, now_ns: int, stats: Callable[[], dict]) -> bool: ...
    def event(self, kind: str, now_ns: int | None = None, **details: Any) -> bool: ...
    def take_goal(self) -> Goal | None: ...
    def estop(self) -> tuple[bool, str]: ...
    def latest_tracks(self) -> Tracks | None: ...


class Outputs(Protocol):
    """Where the loop shows each tick's readings as ROS 2 messages: the ROS 2 bridge and the
    Foxglove live view (`sli.runtime.ros2.outputs`)."""

    def publish(self, now_ns: int, **readings: Any) -> None: ...


class Ros2(Outputs, Protocol):
    """What the loop uses of `sli.runtime.ros2.bridge.Ros2Bridge` (None: ROS 2 off)."""

    def take_goal(self) -> tuple[float, float, float] | None: ...
    def latest_tracks(self) -> Tracks | None: ...
    def pop_events(self) -> list[tuple[str, dict[str, Any]]]: ...


@dataclass
class LoopConfig:
    rate_hz: float = 60.0
    duration_s: float | None = None  # stop after this much loop time
    episodes: int | None = None  # stop after this many finished episodes (simulator)
    seed: int = 0  # first episode's seed; episode i uses seed + i
    pedestrians: str = "sim"  # where tracks come from: sim (the robot), laser, zenoh, ros2, none
    max_goal_distance: float = 20.0
    print_status: Callable[[str], None] | None = None  # gets a one-line status each second
    laser: LaserSettings = field(default_factory=LaserSettings)  # mount pose, window, skip
    inputs: tuple[str, ...] = ()  # enabled inputs that move the robot, e.g. "goals (zenoh)"


@dataclass
class EpisodeResult:
    seed: int
    outcome: str
    time_s: float
    beeps: int


@dataclass
class LoopReport:
    """What `Loop.run()` returns and `--stats-json` writes."""

    ticks: int = 0
    overruns: int = 0
    beeps: int = 0
    loop_time_s: float = 0.0
    stages: dict[str, dict[str, float]] = field(default_factory=dict)
    tick_ms: dict[str, float] = field(default_factory=dict)
    period_jitter_ms: dict[str, float] = field(default_factory=dict)
    episodes: list[EpisodeResult] = field(default_factory=list)
    stop_reasons: dict[str, int] = field(default_factory=dict)
    peak_rss_mb: float = 0.0
    perception: dict[str, Any] = field(default_factory=dict)  # --pedestrians laser: counts, cost
    torch_imported: bool = False  # must stay False: the robot runs without torch


class Loop:
    def __init__(
        self,
        robot: Robot,
        policy: Policy,
        supervisor: SafetySupervisor,
        arbiter: BeepArbiter,
        clock: Clock,
        config: LoopConfig,
        *,
        goal: Goal | None = None,
        telemetry: Telemetry | None = None,
        notifier: SdNotifier | None = None,
        recorder: RunRecorder | None = None,
        ros2: Ros2 | None = None,
        live_view: Outputs | None = None,
        laser_people: LaserPedestrians | None = None,
    ) -> None:
        """`laser_people`: the tracker of `--pedestrians laser` (default: the bundled classifier
        for real lasers)."""
        self.robot = robot
        self.ros2 = ros2
        self._outputs = [o for o in (ros2, live_view) if o is not None]
        self.policy = policy
        self.supervisor = supervisor
        self.arbiter = arbiter
        self.clock = clock
        self.config = config
        self.telemetry = telemetry
        self.recorder = recorder
        self.notifier = notifier or SdNotifier(None)
        self.builder = ObservationBuilder(policy.spec, laser_pose=config.laser.mount)
        self.scan_filter = ScanFilter(config.laser)
        self.period_ns = round(1e9 / config.rate_hz)
        self.goal: Goal | None = None
        self._pending_goal = goal  # checked against the first odometry, like a zenoh goal
        self.episodes: Episodes | None = robot.episodes()
        self.stage_hist = {name: LatencyHistogram() for name in STAGES}
        self.window_hist = {name: LatencyHistogram() for name in (*STAGES, "tick")}
        self.tick_hist = LatencyHistogram()
        self.tick_ring = SampleRing()
        self.period_ring = SampleRing()
        self.report = LoopReport()
        self.command: SafeCommand = SafeCommand(0.0, 0.0, True, ("starting",))
        self.beep_prob = 0.0
        self._stop_requested = False
        self._episode_seed = config.seed
        self._episode_start_ns = 0
        self._episode_beeps = 0
        self._last_tick_start: int | None = None
        self._last_status_ns = 0
        self._stop_counts: dict[str, int] = {}
        self._device_connected: dict[str, bool] = {}
        self.laser_people = laser_people
        if config.pedestrians == "laser" and laser_people is None:
            from sli.drivers.laser_pedestrians import LaserPedestrians

            self.laser_people = LaserPedestrians()
        # Per-scan cost of the laser people tracker (inside the read stage): whole run, window.
        self.perceive_hist = LatencyHistogram()
        self.window_perceive = LatencyHistogram()

    # -- control --------------------------------------------------------------------------

    def request_stop(self) -> None:
        """Ask the loop to finish after the current tick (signal handlers call this)."""
        self._stop_requested = True

    def run(self) -> LoopReport:
        clock = self.clock
        start = clock.now_ns()
        if self.episodes is not None:
            self._start_episode(start)
        deadline = start
        if self.config.inputs:
            self._event(start, "inputs_enabled", inputs=list(self.config.inputs))
        self.notifier.ready("loop running")
        while not self._stop_requested and not self._finished(start, deadline):
            self._tick(deadline)
            deadline += self.period_ns
            now = clock.now_ns()
            if now > deadline:  # overrun: skip the deadlines already past, no catch-up burst
                missed = (now - deadline) // self.period_ns + 1
                self.report.overruns += missed
                deadline += missed * self.period_ns
            self.notifier.watchdog()
            clock.sleep_until(deadline)
        self.report.loop_time_s = (clock.now_ns() - start) / 1e9
        return self._final_report()

    def _finished(self, start_ns: int, now_ns: int) -> bool:
        cfg = self.config
        if cfg.duration_s is not None and now_ns - start_ns >= cfg.duration_s * 1e9:
            return True
        if self.robot.finished():  # a replay that has ended
            return True
        return cfg.episodes is not None and len(self.report.episodes) >= cfg.episodes

    # -- one tick -------------------------------------------------------------------------

    def _tick(self, now: int) -> None:
        perf = time.perf_counter_ns
        t0 = perf()
        if self._last_tick_start is not None and not self.clock.virtual:
            self.period_ring.add((t0 - self._last_tick_start) / 1e6)
        self._last_tick_start = t0

        robot = self.robot
        robot.poll(now)
        scan, odom, safety, devices = (
            self.scan_filter(robot.scan()),
            robot.odometry(),
            robot.safety(),
            robot.devices(),
        )
        self._report_devices(now, devices)
        tracks = self._tracks(scan, odom)
        self._take_inputs(now, odom)
        t1 = perf()

        obs = self.builder.build_from(scan, odom, tracks, self.goal)
        t2 = perf()

        v, omega, self.beep_prob = self.policy.run(obs)
        t3 = perf()

        rel_pos, vel = _relative_tracks(tracks, odom)
        beep = self.arbiter.update(now, self.beep_prob, rel_pos, vel)
        t4 = perf()

        reached = (
            self.goal is not None
            and odom is not None
            and goal_reached(self.goal, (odom.x, odom.y, odom.yaw))
        )
        cmd = self.supervisor.update(
            now,
            v,
            omega,
            scan=scan,
            odometry=odom,
            tracks=tracks,
            safety=safety,
            devices=devices,
            goal_reached=reached,
            has_goal=self.goal is not None,
        )
        robot.set_velocity(cmd.v, cmd.omega)
        if beep:
            robot.beep()
            self.report.beeps += 1
            self._episode_beeps += 1
        self.command = cmd
        for reason in cmd.reasons:
            self._stop_counts[reason] = self._stop_counts.get(reason, 0) + 1
        t5 = perf()

        self._publish(now, odom, scan, obs, cmd, beep, tracks)
        for outputs in self._outputs:
            outputs.publish(
                now, scan=scan, odom=odom, tracks=tracks, command=(cmd.v, cmd.omega), beep=beep,
                sensor_map=obs.sensor_map, resolution=self.policy.spec.resolution,
            )  # fmt: skip
        if self.recorder is not None:
            self.recorder.tick(
                now, scan=scan, odometry=odom, safety=safety, devices=devices,
                command=(cmd.v, cmd.omega), stopped=cmd.stopped, reasons=cmd.reasons,
                beep=beep, beep_prob=self.beep_prob, goal=self.goal, tracks=tracks,
                sensor_map=obs.sensor_map, resolution=self.policy.spec.resolution,
            )  # fmt: skip
            self.recorder.tracks(now, tracks, self._legs(), self.config.pedestrians)
        if self.episodes is not None:
            self._check_episode(now)
        t6 = perf()

        marks = (t0, t1, t2, t3, t4, t5, t6)
        for name, begin, end in zip(STAGES, marks, marks[1:], strict=False):
            self.stage_hist[name].record(end - begin)
            self.window_hist[name].record(end - begin)
        self.tick_hist.record(t6 - t0)
        self.window_hist["tick"].record(t6 - t0)
        self.tick_ring.add((t6 - t0) / 1e6)
        self.report.ticks += 1

    def _report_devices(self, now: int, devices: list[DeviceStatus]) -> None:
        """An event when a device connects or disconnects (the supervisor stops the robot)."""
        for device in devices:
            if self._device_connected.get(device.name) != device.connected:
                self._device_connected[device.name] = device.connected
                self._event(
                    now, "device", name=device.name, connected=device.connected,
                    detail=device.detail,
                )  # fmt: skip
                if not device.connected:
                    self._note(f"device {device.name} disconnected: {device.detail}")

    def _tracks(self, scan: Scan | None, odom: Odometry | None) -> Tracks | None:
        source = self.config.pedestrians
        people = self.laser_people
        if people is not None:
            tracks = people.update(scan, odom)
            if people.scan_ns is not None:
                self.perceive_hist.record(people.scan_ns)
                self.window_perceive.record(people.scan_ns)
            return tracks
        if source == "sim":
            return self.robot.tracks()
        if source == "zenoh" and self.telemetry is not None:
            return self.telemetry.latest_tracks()
        if source == "ros2" and self.ros2 is not None:
            return self.ros2.latest_tracks()
        return None

    def _take_inputs(self, now: int, odom: Odometry | None) -> None:
        telemetry = self.telemetry
        if telemetry is not None:
            active, reason = telemetry.estop()  # latched there until an explicit clear
            if active:
                self.supervisor.trigger_estop(reason or "zenoh")
            else:
                self.supervisor.release_estop()
            goal = telemetry.take_goal()
            if goal is not None:
                self._pending_goal = goal
        if self.ros2 is not None:
            for kind, details in self.ros2.pop_events():
                self._event(now, kind, **details)
            goal = self.ros2.take_goal()
            if goal is not None:
                self._pending_goal = goal
        if self._pending_goal is not None and odom is not None:
            self._set_goal(now, self._pending_goal, odom)
            self._pending_goal = None

    def _set_goal(self, now: int, goal: Goal, odom: Odometry) -> None:
        """Accept a goal, or reject and report it: a rejected goal is never driven to, and the
        robot keeps its previous goal."""
        try:
            goal = check_goal(Goal(*goal), odom.x, odom.y, self.config.max_goal_distance)
        except GoalError as exc:
            self._event(now, "goal_rejected", reason=str(exc))
            self._note(f"goal rejected: {exc}")
            return
        self.goal = goal
        self._event(now, "goal_accepted", x=goal.x, y=goal.y, yaw=goal.yaw)

    def _note(self, line: str) -> None:
        if self.config.print_status is not None:
            self.config.print_status(line)

    def _legs(self) -> np.ndarray | None:
        frame = None if self.laser_people is None else self.laser_people.frame
        return None if frame is None else frame.legs.positions

    def _publish(self, now, odom, scan, obs, cmd: SafeCommand, beep: bool, tracks) -> None:
        for event in self.supervisor.pop_events():
            self._event(
                event.stamp_ns,
                f"{event.kind}_{'started' if event.started else 'cleared'}",
                reason=event.reason,
            )
        if beep:
            self._event(now, "beep", beep_prob=round(self.beep_prob, 4))
        telemetry = self.telemetry
        if telemetry is not None:
            telemetry.publish_state(
                now,
                odom=odom,
                command=(cmd.v, cmd.omega),
                beep=beep,
                beep_prob=self.beep_prob,
                goal=self.goal,
                safety="stopped" if cmd.stopped else "ok",
                reasons=cmd.reasons,
            )
            telemetry.publish_scan(now, scan)
            telemetry.publish_maps(now, obs.sensor_map, obs.ped_map, self.policy.spec.resolution)
            telemetry.publish_tracks(now, tracks, self._legs(), self.config.pedestrians)
            telemetry.publish_stats(now, self._window_stats)
        printer = self.config.print_status
        if printer is not None and now - self._last_status_ns >= 1e9:
            self._last_status_ns = now
            printer(self.status_line(odom))

    def _event(self, now: int, kind: str, **details: Any) -> None:
        if self.telemetry is not None:
            self.telemetry.event(kind, now, **details)
        if self.recorder is not None:
            self.recorder.event(now, kind, details)

    # -- episodes (simulator) -------------------------------------------------------------

    def _start_episode(self, now: int) -> None:
        assert self.episodes is not None
        self.episodes.reset(self._episode_seed)
        if self.laser_people is not None:
            self.laser_people.reset()  # the last episode's people are not in this world
        gx, gy, gyaw = self.episodes.episode_goal()
        self.goal = Goal(gx, gy, gyaw)
        self._episode_start_ns = now
        self._episode_beeps = 0
        self._event(now, "episode_started", seed=self._episode_seed, goal=list(self.goal))

    def _check_episode(self, now: int) -> None:
        assert self.episodes is not None
        outcome = self.episodes.episode_outcome()
        if outcome is None:
            return
        result = EpisodeResult(
            self._episode_seed, outcome, (now - self._episode_start_ns) / 1e9, self._episode_beeps
        )
        self.report.episodes.append(result)
        self._event(now, "episode_finished", **result.__dict__)
        if self.config.print_status is not None:
            self.config.print_status(
                f"episode {len(self.report.episodes)} (seed {result.seed}): {outcome} "
                f"in {result.time_s:.1f} s, {result.beeps} beeps"
            )
        self._episode_seed += 1
        if self.config.episodes is None or len(self.report.episodes) < self.config.episodes:
            self._start_episode(now)

    # -- figures --------------------------------------------------------------------------

    def _window_stats(self) -> dict[str, Any]:
        """Figures of the last stats window (1 s), then the window restarts."""
        window = self.window_hist
        stats = {
            "rate_hz": self.config.rate_hz,
            "ticks": self.report.ticks,
            "overruns": self.report.overruns,
            "beeps": self.report.beeps,
            "stages": {name: window[name].summary() for name in STAGES},
            "tick": window["tick"].summary(),
        }
        if self.laser_people is not None:
            stats["perception"] = self._perception_stats(self.window_perceive)
        for hist in (*window.values(), self.window_perceive):
            hist.reset()
        return stats

    def _perception_stats(self, scan_hist: LatencyHistogram) -> dict[str, Any]:
        """The laser people tracker's counts since the start (clusters beyond the segmentation
        cap included) and the cost per scan that `scan_hist` holds."""
        return {**self.laser_people.perception.stats.counts(), "scan": scan_hist.summary()}

    def status_line(self, odom: Odometry | None) -> str:
        distance = (
            math.hypot(self.goal.x - odom.x, self.goal.y - odom.y)
            if self.goal is not None and odom is not None
            else math.nan
        )
        state = "ok" if not self.command.stopped else "stop:" + ",".join(self.command.reasons)
        inputs = f" | inputs on: {', '.join(self.config.inputs)}" if self.config.inputs else ""
        return (
            f"ticks {self.report.ticks} | tick p99 {self.tick_hist.quantile_ms(0.99):.2f} ms | "
            f"overruns {self.report.overruns} | beeps {self.report.beeps} | "
            f"goal {distance:.2f} m | {state}{inputs}"
        )

    def _final_report(self) -> LoopReport:
        report = self.report
        report.stages = {name: self.stage_hist[name].summary() for name in STAGES}
        ticks = self.tick_ring.values()
        report.tick_ms = _percentiles(ticks)
        periods = self.period_ring.values()
        if len(periods):
            report.period_jitter_ms = _percentiles(np.abs(periods - self.period_ns / 1e6))
        report.stop_reasons = dict(self._stop_counts)
        if self.laser_people is not None:
            report.perception = self._perception_stats(self.perceive_hist)
        report.peak_rss_mb = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        report.torch_imported = "torch" in sys.modules
        return report


def _percentiles(values: np.ndarray) -> dict[str, float]:
    if not len(values):
        return {}
    return {
        "median": round(float(np.median(values)), 4),
        "p99": round(float(np.percentile(values, 99)), 4),
        "max": round(float(np.max(values)), 4),
    }


_EMPTY = np.zeros((0, 2), np.float32)


def _relative_tracks(tracks: Tracks | None, odom: Odometry | None) -> tuple[np.ndarray, np.ndarray]:
    """Pedestrian positions relative to the robot and their velocities (odometry frame)."""
    if tracks is None or odom is None or len(tracks.positions) == 0:
        return _EMPTY, _EMPTY
    return tracks.positions - np.array((odom.x, odom.y), np.float32), tracks.velocities
