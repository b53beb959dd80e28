"""`sli-eval`: evaluate a planner and an interaction policy in the simulator (paper Table II).

    sli-eval --planner expert --interaction fd:1.0 --scenario circular --episodes 500 --seed 0 \\
             [--json out.json] [--render out.png] [--animate out.gif] [--workers N]
    sli-eval [--model M.onnx] --interaction sli ...   (a learned model; default: the bundled one)
    sli-eval [--model M.onnx] --table --episodes 500 --seed 0 --workers 2   (paper Table II)

A learned model runs through the runtime's observation builder and onnxruntime policy. The
planner is the expert unless --planner model, --model, --interaction sli or --table ask for a
model.

Prints a Table II style table; `--json` writes {"aggregate": ..., "episodes": [...], "config":
...}. Bad arguments, parameters or trajectory files: one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

from sli.runtime.interaction import parse_interaction
from sli.sim.metrics import aggregate, format_table
from sli.sim.params import SCENARIOS, SimParams, apply_overrides
from sli.sim.render import ANIMATION_SUFFIXES, render_animation, render_png
from sli.sim.scenarios import make_world
from sli.train.evaluate import ExpertPolicy, evaluate, results_json, trace_episode, write_json
from sli.train.model_planner import DEFAULT_MODEL, ModelPlannerFactory

PLANNERS = ("expert", "model")
# Paper Table II: the methods, in its order, for both scenarios.
TABLE_INTERACTIONS = ("none", "fd:1.0", "fdv:1.0,0.3", "fdv:1.0,0.5", "fdv:1.0,0.7", "sli")
TABLE_SCENARIOS = ("random", "circular")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UsageError(message)


class UsageError(Exception):
    pass


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="sli-eval", description=__doc__.split("\n")[0])
    p.add_argument("--planner", choices=PLANNERS, help="expert or model (see above)")
    p.add_argument("--model", help=f"ONNX model for --planner model (default {DEFAULT_MODEL})")
    p.add_argument("--interaction", default="none", help="none, sli, sli:D, fd:D or fdv:D,V")
    p.add_argument("--table", action="store_true", help="Table II: every method on both scenarios")
    p.add_argument("--scenario", choices=SCENARIOS, default="random")
    p.add_argument("--trajectories", help="ETH/UCY trajectory file for --scenario replay")
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=0, help="episode i uses seed SEED + i")
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--json", help="write the aggregate and per-episode records here")
    p.add_argument("--render", help="PNG of one episode (Fig. 4 style)")
    p.add_argument("--animate", help="GIF or MP4 animation of one episode")
    p.add_argument("--render-episode", type=int, default=0, help="which episode to draw")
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
    out = Path(path)
    if suffixes and out.suffix.lower() not in suffixes:
        raise UsageError(f"{what} {path}: the name must end in {' or '.join(suffixes)}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise UsageError(f"{what} {path}: directory {parent} does not exist or is not writable")


def _prepare(args: argparse.Namespace):
    """Validate everything before the first episode runs."""
    if args.episodes < 1:
        raise UsageError("--episodes must be at least 1")
    if args.seed < 0:
        raise UsageError("--seed must be non-negative")
    if args.workers < 1:
        raise UsageError("--workers must be at least 1")
    if not 0 <= args.render_episode < args.episodes:
        raise UsageError("--render-episode must name one of the evaluated episodes")
    interaction = parse_interaction(args.interaction)
    if args.planner is None:
        wants_model = args.model is not None or args.table or interaction.kind == "sli"
        args.planner = "model" if wants_model else "expert"
    if args.planner == "expert" and args.model is not None:
        raise UsageError("--model needs --planner model")
    if args.planner == "expert" and interaction.kind == "sli":
        raise UsageError("--interaction sli needs a learned model; the expert planner has none")
    if args.table and (args.render or args.animate):
        raise UsageError("--render/--animate draw one evaluation, not a --table")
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
    make_world(args.scenario, args.seed, params)  # a layout or file problem shows up here
    return interaction, params


def _planner_factory(args: argparse.Namespace):
    return ModelPlannerFactory(args.model) if args.planner == "model" else ExpertPolicy


def run_table(args: argparse.Namespace, params: SimParams) -> None:
    """Every Table II method on both scenarios with the same seeds."""
    rows, runs = [], []
    start = time.monotonic()
    for scenario in TABLE_SCENARIOS:
        for text in TABLE_INTERACTIONS:
            interaction = parse_interaction(text)
            if interaction.kind == "sli" and args.planner != "model":
                continue
            records = list(
                evaluate(
                    scenario,
                    args.episodes,
                    args.seed,
                    params,
                    _planner_factory(args),
                    interaction,
                    workers=args.workers,
                )
            )
            agg = aggregate(records)
            rows.append((scenario, interaction.label(), agg))
            runs.append({"scenario": scenario, "interaction": text, "aggregate": agg})
            print(f"{scenario} {interaction.label()}: done", file=sys.stderr, flush=True)
    print(format_table(rows))
    elapsed = time.monotonic() - start
    print(
        f"{len(rows)} x {args.episodes} episodes in {elapsed:.1f} s with {args.workers} worker(s)"
    )
    if args.json:
        config = {
            "planner": args.planner,
            "model": args.model,
            "episodes": args.episodes,
            "seed": args.seed,
            "workers": args.workers,
            "params": {k: _json_value(v) for k, v in asdict(params).items()},
        }
        write_json(args.json, {"table": runs, "config": config})


def run(args: argparse.Namespace) -> None:
    interaction, params = _prepare(args)
    if args.table:
        run_table(args, params)
        return
    start = time.monotonic()
    records = list(
        evaluate(
            args.scenario,
            args.episodes,
            args.seed,
            params,
            _planner_factory(args),
            interaction,
            workers=args.workers,
        )
    )
    elapsed = time.monotonic() - start
    agg = aggregate(records)
    print(format_table([(args.scenario, interaction.label(), agg)]))
    print(f"{args.episodes} episodes in {elapsed:.1f} s with {args.workers} worker(s)")
    if args.json:
        config = {
            "planner": args.planner,
            "model": args.model,
            "interaction": args.interaction,
            "method": interaction.label(),
            "scenario": args.scenario,
            "episodes": args.episodes,
            "seed": args.seed,
            "workers": args.workers,
            "params": {k: _json_value(v) for k, v in asdict(params).items()},
        }
        write_json(args.json, results_json(records, config))
    if args.render or args.animate:
        seed = args.seed + args.render_episode
        planner = _planner_factory(args)()
        _, trace = trace_episode(args.scenario, seed, params, planner, interaction)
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
        return 2
    except KeyboardInterrupt:
        print("sli-eval: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
