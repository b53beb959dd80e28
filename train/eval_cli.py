"""`sli-eval`: evaluate a planner and an interaction policy in the simulator (paper Table II).

    sli-eval --interaction fd:1.0 --scenario circular --episodes 500 --seed 0 \\
             [--json out.json] [--render out.png] [--animate out.gif] [--workers N]
    sli-eval [--model M.onnx] --interaction sli ...   (default model: the bundled one)
    sli-eval --planner expert --interaction fd:1.0 ...   (the privileged expert drives)
    sli-eval [--model M.onnx] --table --episodes 500 --seed 0 --workers 2 [--plot frontier.png]
    sli-eval --ray HOST:PORT|auto|local [--workers N] ...   (episodes as Ray tasks)

The planner is the learned model (through the runtime's observation builder and onnxruntime
policy) for every interaction unless --planner expert is given. Beeps are decided as on the
robot: the runtime's beep arbiter (--beep-threshold, --beep-hysteresis, --beep-interval as in
`sli-runtime`) and beeps that sound for --beep-duration. The planner and the beep rules see the
simulated tracker's tracks, or with --pedestrians laser those of the robot's laser people
tracker (`sli.perception`) on the simulated scans, so that a table shows what perception costs.

Prints a Table II style table naming the planner; `--json` writes {"aggregate": ...,
"episodes": [...], "config": ...}. `--table` evaluates Base, FD(d) for d = 0.5 .. 1.0,
FDV(1.0, v) for v = 0.3, 0.5, 0.7, SLI and the expert (Base) on both scenarios, and draws
success against beep rate (`--plot`, default frontier.png). With `--ray` the episodes run on
a Ray cluster (docs/cluster.md) and give the same records as the local worker processes. Bad
arguments, parameters, trajectory files or an unreachable cluster: one line on stderr and exit
status 2; a worker lost for good: one line and exit status 1.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

from sli.options.numbers import SEED_MAX, integer, real
from sli.options.parser import OneLineParser
from sli.options.paths import writable_file
from sli.runtime.arbiter import add_beep_arguments
from sli.runtime.interaction import parse_interaction
from sli.sim.metrics import aggregate, format_table
from sli.sim.params import SCENARIOS, SimParams, apply_overrides
from sli.sim.render import ANIMATION_SUFFIXES, render_animation, render_png
from sli.sim.scenarios import make_world
from sli.spec import BEEP_DURATION_S
from sli.train.cluster import ClusterUnavailable, connect, exit_now
from sli.train.episode import MAX_BEEP_DURATION_S, BeepSettings
from sli.train.evaluate import ExpertPolicy, evaluate, results_json, trace_episode, write_json
from sli.train.frontier import write_frontier
from sli.train.model_planner import DEFAULT_MODEL, ModelPlannerFactory
from sli.train.processes import MAX_WORKERS, WorkerLost, Workers
from sli.train.progress import Progress, log

PLANNERS = ("expert", "model")
# The paper's Table II methods, the FD(d) sweep around its FD(1.0), and the privileged expert.
FD_SWEEP = ("fd:0.5", "fd:0.6", "fd:0.7", "fd:0.8", "fd:0.9", "fd:1.0")
FDV_SWEEP = ("fdv:1.0,0.3", "fdv:1.0,0.5", "fdv:1.0,0.7")
TABLE_INTERACTIONS = ("none", *FD_SWEEP, *FDV_SWEEP, "sli")
TABLE_SCENARIOS = ("random", "circular")
EXPERT_ROW = "Expert"  # the expert planner without beeps, next to the model's rows
MAX_EPISODES = 10**7


class UsageError(Exception):
    pass


TRACKS = {"sim": "simulated tracker", "laser": "laser people tracker"}


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog="sli-eval", description=__doc__.split("\n")[0])
    p.add_argument("--planner", choices=PLANNERS, default="model", help="default: model")
    p.add_argument("--model", help=f"ONNX model of the planner (default {DEFAULT_MODEL})")
    p.add_argument("--interaction", default="none", help="none, sli, sli:D, fd:D or fdv:D,V")
    p.add_argument(
        "--pedestrians",
        choices=tuple(TRACKS),
        default="sim",
        help="tracks the policy sees: the simulated tracker's or the laser people tracker's",
    )
    p.add_argument("--table", action="store_true", help="Table II: every method on both scenarios")
    p.add_argument("--scenario", choices=SCENARIOS, default="random")
    p.add_argument("--trajectories", help="ETH/UCY trajectory file for --scenario replay")
    p.add_argument("--episodes", type=integer(1, MAX_EPISODES), default=500)
    p.add_argument(
        "--seed", type=integer(0, SEED_MAX), default=0, help="episode i uses seed SEED + i"
    )
    p.add_argument(
        "--workers",
        type=integer(1, MAX_WORKERS),
        help="worker processes (default 1), or with --ray tasks at a time (default: the "
        "cluster's CPUs)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run the episodes on Ray: HOST:PORT of a head, auto, or local (needs the cluster "
        "extra)",
    )
    add_beep_arguments(p)
    p.add_argument(
        "--beep-duration",
        type=real(0, MAX_BEEP_DURATION_S, above=True, unit="s"),
        default=BEEP_DURATION_S,
        metavar="S",
        help="default %(default)s s",
    )
    p.add_argument("--json", help="write the aggregate and per-episode records here")
    p.add_argument(
        "--plot", help="--table: PNG of success against beep rate (default frontier.png)"
    )
    p.add_argument("--render", help="PNG of one episode (Fig. 4 style)")
    p.add_argument("--animate", help="GIF or MP4 animation of one episode")
    p.add_argument(
        "--render-episode",
        type=integer(0, MAX_EPISODES - 1),
        default=0,
        help="which episode to draw",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a simulator parameter (docs/simulator.md), repeatable",
    )
    return p


def _check_output(path: str | None, suffixes: tuple[str, ...], what: str) -> None:
    if path is None:
        return
    if suffixes and Path(path).suffix.lower() not in suffixes:
        raise UsageError(f"{what} {path}: the name must end in {' or '.join(suffixes)}")
    try:
        writable_file(path)
    except argparse.ArgumentTypeError as exc:
        raise UsageError(f"{what} {exc}") from None


def _prepare(args: argparse.Namespace):
    """Validate everything before the first episode runs."""
    if not 0 <= args.render_episode < args.episodes:
        raise UsageError("--render-episode must name one of the evaluated episodes")
    interaction = parse_interaction(args.interaction)
    if args.planner == "expert" and args.model is not None:
        raise UsageError("--model needs --planner model")
    if args.planner == "expert" and interaction.kind == "sli" and not args.table:
        raise UsageError("--interaction sli needs a learned model; the expert planner has none")
    if args.table and (args.render or args.animate):
        raise UsageError("--render/--animate draw one evaluation, not a --table")
    if args.plot is not None and not args.table:
        raise UsageError("--plot draws a --table")
    if args.table and args.plot is None:
        args.plot = "frontier.png"
    try:
        beep = BeepSettings(
            args.beep_threshold, args.beep_hysteresis, args.beep_interval, args.beep_duration
        )
    except ValueError as exc:
        raise UsageError(f"--beep-*: {exc}") from None
    if args.planner == "model":
        from sli.runtime.policy import Policy, PolicyError

        args.model = args.model or str(DEFAULT_MODEL)
        try:
            Policy.load(args.model)  # a bad model is refused before any episode runs
        except PolicyError as exc:
            raise UsageError(str(exc)) from None
    overrides = list(args.set)
    if args.trajectories is not None:
        if args.scenario != "replay":
            raise UsageError("--trajectories only applies to --scenario replay")
        overrides.append(f"replay_trajectories={args.trajectories}")
    params = apply_overrides(SimParams(), overrides)
    _check_output(args.json, (), "--json")
    _check_output(args.render, (".png",), "--render")
    _check_output(args.animate, ANIMATION_SUFFIXES, "--animate")
    _check_output(args.plot, (".png",), "--plot")
    make_world(args.scenario, args.seed, params)  # a layout or file problem shows up here
    args.pool = _workers(args.workers, args.ray)
    args.workers = args.pool.count
    return interaction, params, beep


def _workers(count: int | None, ray: str | None) -> Workers:
    """Local processes, or Ray tasks: joined now, so an unreachable cluster stops the run
    before its first episode."""
    if ray is None:
        return Workers(count or 1)
    cpus = connect(ray, count)
    return Workers(count or max(cpus, 1), ray)


def _where(args: argparse.Namespace) -> str:
    where = f"{args.workers} worker(s)"
    return f"{where} on Ray ({args.ray})" if args.ray else where


def _planner_factory(planner: str, model: str | None):
    return ModelPlannerFactory(model) if planner == "model" else ExpertPolicy


def _planner_name(planner: str, model: str | None) -> str:
    return f"model {model}" if planner == "model" else "expert"


def _replay_mode(scenario: str, params: SimParams) -> str | None:
    return params.replay_mode if scenario == "replay" else None


def _config(args: argparse.Namespace, params: SimParams, beep: BeepSettings) -> dict:
    return {
        "planner": args.planner,
        "model": args.model,
        "episodes": args.episodes,
        "seed": args.seed,
        "workers": args.workers,
        "ray": args.ray,
        "pedestrians": args.pedestrians,
        "beep": asdict(beep),
        "params": {k: _json_value(v) for k, v in asdict(params).items()},
    }


def _records(args, scenario, params, planner, interaction, beep, name: str) -> list:
    bar = Progress(name, args.episodes)
    records = []
    factory = _planner_factory(planner, args.model if planner == "model" else None)
    for record in evaluate(
        scenario,
        args.episodes,
        args.seed,
        params,
        factory,
        interaction,
        args.pool,
        beep,
        args.pedestrians,
    ):
        records.append(record)
        bar.update(len(records))
    return records


def _table_methods(planner: str) -> list[tuple[str, str, str]]:
    """(planner, interaction, method label) of every row of one scenario."""
    rows = [
        (planner, text, parse_interaction(text).label())
        for text in TABLE_INTERACTIONS
        if planner == "model" or text != "sli"
    ]
    if planner == "model":
        rows.append(("expert", "none", EXPERT_ROW))
    return rows


def run_table(args: argparse.Namespace, params: SimParams, beep: BeepSettings) -> None:
    """Every method on both scenarios with the same seeds."""
    rows, runs = [], []
    start = time.monotonic()
    methods = [(s, *m) for s in TABLE_SCENARIOS for m in _table_methods(args.planner)]
    log(f"sli-eval --table: {len(methods)} methods x {args.episodes} episodes, planner "
        f"{_planner_name(args.planner, args.model)}")  # fmt: skip
    for k, (scenario, planner, text, method) in enumerate(methods, start=1):
        interaction = parse_interaction(text)
        name = f"[{k}/{len(methods)}] {scenario} {method}"
        records = _records(args, scenario, params, planner, interaction, beep, name)
        agg = aggregate(records)
        rows.append((scenario, planner, method, agg))
        runs.append(
            {
                "scenario": scenario,
                "planner": planner,
                "method": method,
                "interaction": text,
                "aggregate": agg,
            }
        )
    print(format_table(rows))
    elapsed = time.monotonic() - start
    print(f"planner: {_planner_name(args.planner, args.model)}, tracks: {TRACKS[args.pedestrians]}")
    print(f"{len(rows)} x {args.episodes} episodes in {elapsed:.1f} s with {_where(args)}")
    write_frontier(runs, args.plot)
    print(f"frontier: {args.plot}")
    if args.json:
        write_json(args.json, {"table": runs, "config": _config(args, params, beep)})


def run(args: argparse.Namespace) -> None:
    interaction, params, beep = _prepare(args)
    if args.table:
        run_table(args, params, beep)
        return
    start = time.monotonic()
    name = f"{args.scenario} {interaction.label()}"
    records = _records(args, args.scenario, params, args.planner, interaction, beep, name)
    elapsed = time.monotonic() - start
    agg = aggregate(records)
    print(format_table([(args.scenario, args.planner, interaction.label(), agg)]))
    print(f"planner: {_planner_name(args.planner, args.model)}, tracks: {TRACKS[args.pedestrians]}")
    mode = _replay_mode(args.scenario, params)
    if mode is not None:
        print(f"replay: {mode} ({params.replay_trajectories})")
    print(f"{args.episodes} episodes in {elapsed:.1f} s with {_where(args)}")
    if args.json:
        config = _config(args, params, beep) | {
            "interaction": args.interaction,
            "method": interaction.label(),
            "scenario": args.scenario,
            "replay_mode": mode,
        }
        write_json(args.json, results_json(records, config))
    if args.render or args.animate:
        seed = args.seed + args.render_episode
        planner = _planner_factory(args.planner, args.model)()
        _, trace = trace_episode(
            args.scenario, seed, params, planner, interaction, beep, args.pedestrians
        )
        if args.render:
            render_png(trace, args.render)
        if args.animate:
            render_animation(trace, args.animate)


def _json_value(value):
    """Strict JSON has no infinities: write them as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def main(argv: list[str] | None = None) -> int:
    try:
        run(build_parser().parse_args(argv))
    except (UsageError, ValueError) as exc:
        print(f"sli-eval: error: {exc}", file=sys.stderr)
        if isinstance(exc, ClusterUnavailable) and exc.stuck:
            exit_now(2)
        return 2
    except WorkerLost as exc:
        print(f"sli-eval: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("sli-eval: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
