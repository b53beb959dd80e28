"""`sli-runtime`: run the navigation policy on a robot (the built-in simulator by default).

Exit codes: 0 after a normal end or SIGINT/SIGTERM (zero velocity sent first), 2 for bad
arguments, a refused model, goal or zenoh configuration, or a robot that cannot start, 1 when
the loop fails while running (the robot is stopped before the error is reported).
"""

from __future__ import annotations

import argparse
import gc
import json
import logging
import os
import signal
import sys
import time
from contextlib import ExitStack
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sli.drivers.base import Robot, RobotError
from sli.drivers.recording import Recorder
from sli.drivers.recording_format import RecordingError
from sli.options.numbers import SEED_MAX, integer, real
from sli.options.parser import OneLineParser, add_duration_option
from sli.options.paths import writable_file
from sli.runtime import config as config_file
from sli.runtime.arbiter import BeepArbiter, add_beep_arguments
from sli.runtime.goal import DEFAULT_MAX_DISTANCE, GoalError, parse_goal
from sli.runtime.interaction import parse_interaction
from sli.runtime.laser import LaserSettings
from sli.runtime.loop import Loop, LoopConfig, LoopReport
from sli.runtime.policy import DEFAULT_MODEL, Policy, PolicyError
from sli.runtime.realtime import make_realtime
from sli.runtime.recording import RunRecorder
from sli.runtime.ros2.options import add_ros2_arguments
from sli.runtime.safety import MAX_STALE_S, SafetyConfig, SafetySupervisor
from sli.runtime.sdnotify import SdNotifier
from sli.runtime.telemetry import Telemetry, check_robot_id
from sli.runtime.telemetry_payloads import MAX_COORDINATE
from sli.runtime.timing import RealClock, VirtualClock
from sli.runtime.zenoh_session import (
    ZenohConfigError,
    add_zenoh_arguments,
    open_session,
    options_from_args,
)

if TYPE_CHECKING:  # the laser tracker (scipy) loads only when --pedestrians laser asks for it
    from sli.drivers.laser_pedestrians import LaserPedestrians

ROBOTS = ("sim", "kobuki", "replay")
SHUTDOWN_LINGER_S = 0.2
LOOPBACK = "127.0.0.1"  # where the live view listens unless told otherwise
SCENARIOS = ("random", "circular", "replay")
MAX_RATE_HZ = 1000.0
MAX_EPISODES = 10**9
MAX_CPU = 4095  # CPU numbers of the largest machines; beyond it a number is a typo


class UsageError(Exception):
    """Bad input that ends the program with one line and exit code 2."""


class _DefaultsHelpFormatter(argparse.HelpFormatter):
    """Adds each option's default to its help, unless the help names it or there is none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or default is None or default is False or default == []:
            return text
        if default is argparse.SUPPRESS:
            return text
        return f"{text} (default: %(default)s)".lstrip()


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="sli-runtime",
        description="Run the SLI navigation policy (ONNX) in a fixed-rate loop on a robot: "
        "observation, policy, beep arbiter, safety supervisor, zenoh telemetry.",
        formatter_class=_DefaultsHelpFormatter,
    )
    p.add_argument(
        "--config",
        type=Path,
        metavar="FILE.toml",
        help="configuration file (docs/robot-setup.md); flags given here override it",
    )
    p.add_argument(
        "--print-config", action="store_true", help="print the effective configuration and exit"
    )
    p.add_argument("--robot", choices=ROBOTS, default="sim", help="which robot (default: sim)")
    p.add_argument(
        "--model", type=Path, help="ONNX policy exported by sli-export (default: bundled model)"
    )
    p.add_argument(
        "--rate",
        type=real(0, MAX_RATE_HZ, above=True, unit="Hz"),
        default=60.0,
        help="loop rate in Hz, at most 1000 (default: 60)",
    )
    add_duration_option(p)
    p.add_argument("--realtime", action="store_true", help="SCHED_FIFO and CPU pinning if allowed")
    p.add_argument(
        "--cpu",
        type=integer(0, MAX_CPU),
        help="CPU to pin the loop to with --realtime (default: last)",
    )
    p.add_argument(
        "--stats-json", type=writable_file, metavar="FILE", help="write timing and outcomes"
    )
    p.add_argument(
        "--record",
        type=writable_file,
        metavar="FILE.mcap",
        help="record raw device bytes, readings, commands and events (never overwrites)",
    )
    p.add_argument("--quiet", action="store_true", help="no status lines")

    sim = p.add_argument_group("simulator (--robot sim)")
    sim.add_argument("--scenario", choices=SCENARIOS, default="random", help="crowd scenario")
    sim.add_argument(
        "--trajectories",
        type=Path,
        metavar="FILE",
        help="pedestrian trajectories (ETH/UCY `frame id x y`) for --scenario replay",
    )
    sim.add_argument(
        "--episodes", type=integer(1, MAX_EPISODES), metavar="N", help="stop after N episodes"
    )
    sim.add_argument(
        "--seed",
        type=integer(0, SEED_MAX),
        default=0,
        help="first episode's seed (then +1 each)",
    )
    sim.add_argument(
        "--fast", action="store_true", help="simulated or replayed time, as fast as possible"
    )

    replay = p.add_argument_group("replay (--robot replay)")
    replay.add_argument("--replay", type=Path, metavar="FILE.mcap", help="recording to replay")

    nav = p.add_argument_group("navigation")
    nav.add_argument("--goal", metavar="X,Y[,YAW]", help="goal in the odometry frame (m, rad)")
    nav.add_argument("--accept-goals", action="store_true", help="accept goals on sli/<id>/goal")
    nav.add_argument(
        "--max-goal-distance",
        type=real(0, MAX_COORDINATE, above=True, unit="m"),
        default=DEFAULT_MAX_DISTANCE,
        metavar="M",
        help="refuse goals farther from the robot",
    )
    nav.add_argument(
        "--interaction",
        default="sli",
        help="when to beep: sli (the model), sli:D (the model, while somebody is within D m), "
        "fd:D, fdv:D,V or none (default: sli)",
    )
    add_beep_arguments(nav)
    nav.add_argument(
        "--pedestrians",
        choices=("sim", "laser", "zenoh", "ros2", "none"),
        help="pedestrian tracks: the simulator's, the robot's own laser people tracker, an "
        "external tracker on sli/<id>/pedestrians or on ROS 2 /people (with --ros2), or none "
        "(default: sim on the simulator, laser on a real robot, none on a replay)",
    )
    nav.add_argument(
        "--leg-classifier",
        metavar="real|sim|FILE",
        help="leg classifier of --pedestrians laser: the bundled one for real lasers, the one "
        "for the simulator's, or a file (default: sim on the simulator, real otherwise)",
    )

    safety = p.add_argument_group("safety (timeouts in s, at most 1; docs/safety.md)")
    defaults = SafetyConfig()
    stale = real(0, MAX_STALE_S, above=True, unit="s")
    safety.add_argument(
        "--scan-timeout",
        type=stale,
        default=defaults.scan_timeout_s,
        metavar="S",
        help="stop on an older scan",
    )
    safety.add_argument(
        "--odom-timeout",
        type=stale,
        default=defaults.odometry_timeout_s,
        metavar="S",
        help="stop on older odometry",
    )
    safety.add_argument(
        "--tracks-timeout",
        type=stale,
        default=defaults.tracks_timeout_s,
        metavar="S",
        help="stop on older tracks",
    )

    devices = p.add_argument_group("devices (--robot kobuki)")
    devices.add_argument("--kobuki-port", default="/dev/kobuki", metavar="PATH", help="base")
    devices.add_argument("--hokuyo-port", default="/dev/hokuyo", metavar="PATH", help="laser")

    tele = p.add_argument_group("telemetry")
    tele.add_argument(
        "--robot-id",
        type=check_robot_id,
        help="zenoh key prefix sli/<id>/ (default: the robot kind)",
    )
    tele.add_argument("--no-telemetry", action="store_true", help="open no zenoh session")
    add_zenoh_arguments(p)
    add_ros2_arguments(p)
    live = p.add_argument_group("Foxglove live view (docs/ros2.md; the `live` extra)")
    live.add_argument(
        "--foxglove", action="store_true", help="serve a live view to Foxglove (WebSocket)"
    )
    live.add_argument(
        "--foxglove-host",
        default=LOOPBACK,
        metavar="ADDR",
        help="address to listen on; another than loopback lets anyone who reaches it watch",
    )
    live.add_argument(
        "--foxglove-port",
        type=integer(1, 65535),
        default=8765,
        metavar="PORT",
        help="WebSocket port",
    )
    return p


def make_robot(args: argparse.Namespace, recorder: Recorder | None = None) -> Robot:
    if args.robot == "sim":
        from sli.drivers.sim_robot import SimParams, SimRobot

        params = SimParams(replay_trajectories=str(args.trajectories or ""))
        try:
            return SimRobot(scenario=args.scenario, seed=args.seed, params=params)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if args.robot == "kobuki":
        from sli.drivers.kobuki import KobukiConfig
        from sli.drivers.turtlebot import TurtleBot

        return TurtleBot(
            kobuki_port=args.kobuki_port,
            hokuyo_port=args.hokuyo_port,
            raw_tap=None if recorder is None else recorder.device_tap,
            kobuki_config=KobukiConfig(command_timeout_s=args.kobuki_cmd_vel_timeout),
            laser_cluster=args.laser_cluster,
        )
    if args.replay is None:
        raise UsageError("--robot replay needs --replay FILE.mcap")
    from sli.drivers.replay_robot import ReplayRobot

    return ReplayRobot(args.replay)


def _load(args: argparse.Namespace) -> tuple[Policy, BeepArbiter, LoopConfig, SafetyConfig]:
    if args.fast and args.robot == "kobuki":
        raise UsageError("--fast runs simulated time and needs --robot sim or replay")
    if args.replay is not None and args.robot != "replay":
        raise UsageError("--replay FILE needs --robot replay")
    try:
        interaction = parse_interaction(args.interaction)
    except ValueError as exc:
        raise UsageError(f"--interaction: {exc}") from None
    try:
        arbiter = BeepArbiter(
            args.beep_threshold, args.beep_hysteresis, args.beep_interval, interaction
        )
    except ValueError as exc:
        raise UsageError(f"--beep-threshold/--beep-hysteresis: {exc}") from None
    pedestrians = (
        args.pedestrians or {"sim": "sim", "kobuki": "laser", "replay": "none"}[args.robot]
    )
    if pedestrians == "sim" and args.robot != "sim":
        raise UsageError("--pedestrians sim needs --robot sim")
    if pedestrians == "ros2" and not args.ros2:
        raise UsageError("--pedestrians ros2 needs --ros2")
    try:
        safety = SafetyConfig(
            scan_timeout_s=args.scan_timeout,
            odometry_timeout_s=args.odom_timeout,
            tracks_timeout_s=args.tracks_timeout,
            tracks_required=pedestrians != "none",
            v_max=args.safety_v_max,
            w_min=-args.safety_w_max,
            w_max=args.safety_w_max,
            v_accel=args.safety_v_accel,
            v_decel=args.safety_v_decel,
            w_accel=args.safety_w_accel,
            w_decel=args.safety_w_decel,
            contact_clear_hold_s=args.safety_contact_clear_hold,
            battery_stop_v=args.safety_battery_stop_v,
            battery_warn_v=args.safety_battery_warn_v,
        )
        laser = LaserSettings(
            x=args.laser_x,
            y=args.laser_y,
            yaw=args.laser_yaw,
            angle_min=args.laser_angle_min,
            angle_max=args.laser_angle_max,
            skip=args.laser_skip,
            frame_id=args.laser_frame_id,
        )
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    policy = Policy.load(args.model or DEFAULT_MODEL)
    config = LoopConfig(
        rate_hz=args.rate,
        duration_s=args.duration,
        episodes=args.episodes,
        seed=args.seed,
        pedestrians=pedestrians,
        max_goal_distance=args.max_goal_distance,
        print_status=None if args.quiet else _print_status,
        laser=laser,
        inputs=enabled_inputs(args),
    )
    return policy, arbiter, config, safety


def _laser_people(args: argparse.Namespace, config: LoopConfig) -> LaserPedestrians | None:
    """The laser people tracker of `--pedestrians laser`, with the classifier its laser needs."""
    if config.pedestrians != "laser":
        if args.leg_classifier is not None:
            raise UsageError("--leg-classifier needs --pedestrians laser")
        return None
    from sli.drivers.laser_pedestrians import LaserPedestrians

    try:
        return LaserPedestrians(args.leg_classifier or ("sim" if args.robot == "sim" else "real"))
    except ValueError as exc:
        raise UsageError(f"--leg-classifier: {exc}") from None


def enabled_inputs(args: argparse.Namespace) -> tuple[str, ...]:
    """The inputs that can move the robot and are switched on, for the status line and events."""
    if not args.accept_goals:
        return ()
    zenoh_goals = () if args.no_telemetry else ("goals (zenoh sli/<id>/goal)",)
    return zenoh_goals + (("goals (ROS 2 /goal_pose)",) if args.ros2 else ())


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The command line over the configuration file (`--config`) over the defaults."""
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else argv
    args = parser.parse_args(argv)
    file_values = {} if args.config is None else config_file.load(args.config, parser)
    return config_file.apply(args, file_values, config_file.explicit_dests(parser, argv))


def _print_status(line: str) -> None:
    print(line, flush=True)


def _write_json(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # a failed write leaves no temporary file behind


def summary(report: LoopReport) -> str:
    lines = [
        f"ticks {report.ticks} in {report.loop_time_s:.1f} s, overruns {report.overruns}, "
        f"beeps {report.beeps}",
        "tick ms: median {median} p99 {p99} max {max}".format(**report.tick_ms)
        if report.tick_ms
        else "tick ms: -",
    ]
    if report.period_jitter_ms:
        lines.append(
            "period jitter ms: median {median} p99 {p99}".format(**report.period_jitter_ms)
        )
    if report.perception:
        p, scan = report.perception, report.perception["scan"]
        lines.append(
            f"laser people: {p['scans']} scans, {p['legs']} legs, {p['tracks_born']} tracks "
            f"born, {p['capped_scans']} scans over the cluster cap; per scan ms: median "
            f"{scan['median_ms']} p99 {scan['p99_ms']}"
        )
    if report.episodes:
        outcomes: dict[str, int] = {}
        for episode in report.episodes:
            outcomes[episode.outcome] = outcomes.get(episode.outcome, 0) + 1
        counts = ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items()))
        lines.append(f"episodes {len(report.episodes)}: {counts}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    try:
        args = parse_args(argv)
    except config_file.ConfigError as exc:
        print(f"sli-runtime: {exc}", file=sys.stderr)
        return 2
    if args.print_config:
        print(config_file.effective(args), end="")
        return 0
    # Drivers report reconnects and device trouble through logging: one line each on stderr.
    logging.basicConfig(
        level=logging.WARNING, format="sli-runtime: %(levelname)s: %(name)s: %(message)s"
    )
    try:
        return _run(args)
    except (
        UsageError,
        PolicyError,
        GoalError,
        ZenohConfigError,
        RobotError,
        RecordingError,
    ) as exc:
        print(f"sli-runtime: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    policy, arbiter, config, safety = _load(args)
    laser_people = _laser_people(args, config)
    goal = parse_goal(args.goal) if args.goal else None
    clock = VirtualClock() if args.fast else RealClock()
    robot_id = args.robot_id or args.robot
    notifier = SdNotifier.from_env()
    if config.pedestrians == "none" and not args.quiet:
        print(
            "sli-runtime: warning: no pedestrian source, the pedestrian map stays empty",
            file=sys.stderr,
        )

    loops: list[Loop] = []  # the status queryable may be asked before the loop exists
    with ExitStack() as stack:
        telemetry = ros2 = None
        if not args.no_telemetry or args.ros2:
            session = open_session(options_from_args(args))
            stack.callback(session.close)  # after telemetry and ROS 2 have undeclared
        if not args.no_telemetry:
            telemetry = stack.enter_context(
                Telemetry(
                    session,
                    robot_id,
                    accept_goals=args.accept_goals,
                    status=lambda: _status(loops[0], policy, config) if loops else {},
                    clock=clock.now_ns,
                )
            )
        if args.ros2:
            ros2 = stack.enter_context(_open_ros2(args, session, clock, policy, config))
        live_view = None
        if args.foxglove:
            live_view = stack.enter_context(_open_live_view(args, clock, policy, config))
        recorder = None
        if args.record is not None:
            recorder = stack.enter_context(_open_recorder(args, policy, config))
        robot = make_robot(args, recorder)
        robot.start()
        stack.callback(robot.close)  # closes before the recorder: the last device bytes get in
        loop = Loop(
            robot,
            policy,
            SafetySupervisor(safety),
            arbiter,
            clock,
            config,
            goal=goal,
            telemetry=telemetry,
            notifier=notifier,
            recorder=None
            if recorder is None
            else RunRecorder(
                recorder, laser=config.laser, pedestrian_radius=policy.spec.pedestrian_radius
            ),
            ros2=ros2,
            live_view=live_view,
            laser_people=laser_people,
        )
        loops.append(loop)
        stops: list[str] = []

        def on_signal(signum: int, _frame: object) -> None:
            stops.append(signal.Signals(signum).name)
            loop.request_stop()

        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_signal)
        if args.realtime:
            note = make_realtime(args.cpu)
            if note:
                print(f"sli-runtime: warning: {note}", file=sys.stderr)
        gc.collect()
        gc.freeze()  # start-up objects never need scanning again: shorter collector pauses
        try:
            report = loop.run()
        except Exception as exc:
            _stop(robot, notifier, telemetry, "loop_failed")  # stop first, then report
            print(f"sli-runtime: loop failed: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 1
        _stop(robot, notifier, telemetry, stops[0] if stops else "finished")
    if not args.quiet:
        print(summary(report))
    if args.stats_json:
        _write_json(args.stats_json, asdict(report))
    return 0


def _open_ros2(args, session, clock, policy: Policy, config: LoopConfig) -> Any:
    """The ROS 2 bridge; its modules load only when it is asked for."""
    from sli.runtime.ros2 import options
    from sli.runtime.ros2.bridge import Ros2Bridge
    from sli.runtime.ros2.rmw_zenoh import Ros2NameError

    try:
        ros2 = options.options_from_args(args, config.laser, policy.spec.pedestrian_radius)
        return Ros2Bridge(session, ros2, clock.now_ns)
    except (ValueError, Ros2NameError) as exc:
        raise UsageError(str(exc)) from None


def _open_live_view(args, clock, policy: Policy, config: LoopConfig) -> Any:
    """The Foxglove live view; foxglove-sdk is imported only when it is asked for."""
    from sli.runtime.live_view import LiveView, LiveViewError
    from sli.runtime.ros2.options import OutputSettings

    settings = OutputSettings(laser=config.laser, pedestrian_radius=policy.spec.pedestrian_radius)
    try:
        view = LiveView(settings, args.foxglove_host, args.foxglove_port, clock.now_ns)
    except LiveViewError as exc:
        raise UsageError(str(exc)) from None
    if args.foxglove_host != LOOPBACK:
        print(
            f"sli-runtime: warning: the Foxglove live view on {args.foxglove_host} has no access "
            "control: whoever reaches it sees the robot's sensors",
            file=sys.stderr,
        )
    if not args.quiet:
        _print_status(f"Foxglove live view: {view.url}")
    return view


def _open_recorder(args: argparse.Namespace, policy: Policy, config: LoopConfig) -> Recorder:
    metadata = {
        "command": " ".join(sys.argv),
        "robot": args.robot,
        "model_sha256": policy.metadata.get("file_sha256", ""),
    }
    return Recorder(
        args.record, metadata=metadata, profile="ros2", laser_frame=config.laser.frame_id
    )


def _stop(robot: Robot, notifier: SdNotifier, telemetry: Any, why: str) -> None:
    """Zero velocity to the robot, then tell systemd and the telemetry subscribers."""
    robot.set_velocity(0.0, 0.0)
    notifier.stopping()
    if telemetry is not None:
        telemetry.event("shutdown", reason=why, command=[0.0, 0.0])
        time.sleep(SHUTDOWN_LINGER_S)  # closing the session at once can drop this last event


def _status(loop: Loop, policy: Policy, config: LoopConfig) -> dict[str, Any]:
    """The runtime's part of the `sli/<id>/status` reply (called on a zenoh thread)."""
    return {
        "model": policy.metadata,
        "safety": loop.supervisor.state(),
        "pedestrians": config.pedestrians,
        "interaction": loop.arbiter.interaction.label(),
        "goal": None if loop.goal is None else list(loop.goal),
        "ticks": loop.report.ticks,
    }


if __name__ == "__main__":
    sys.exit(main())
