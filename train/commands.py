"""The training subcommands of `sli-train` (registered by `sli.train.cli.build_parser`):

sli-train all --out DIR [--smoke] [--arch compact] [--seed 0] [--workers 2]
              [--ray HOST:PORT|auto|local]
sli-train label stats LABELS.npz
sli-train label render LABELS.npz --out DIR [--count N] [--only beep|no_beep] [--start K]
sli-train label apply LABELS.npz DECISIONS.csv [-o OUT.npz]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from sli.options.numbers import SEED_MAX, integer, real
from sli.train.arrays import DataError
from sli.train.processes import MAX_WORKERS

# The names of `sli.models.ARCHS`, spelled out so that parsing the command line does not load
# torch: an unreachable --ray address is refused before that (a test checks they agree).
ARCH_CHOICES = ("compact", "paper")
MAX_PPO_ITERATIONS = 10**6
MAX_ROUND_EPISODES = 100_000  # per scenario: a round's seeds span at most 100,000 (pipeline.py)
MAX_DAGGER_ROUNDS = 6  # a seventh round would reach the PPO seeds (pipeline.py checks it)
MAX_ORACLE_WAIT_STEPS = 24  # one step short of the oracle's 25-step horizon
MAX_SL_SAMPLES = 40_000  # what the label stages' 4 batches of 200 episodes hold at most
MAX_SLI_DAGGER_ROUNDS = 10  # each round costs about as much as the relabel stage and an SL
MAX_SILENT_EVERY = 1000  # past the number of environments, only the first is silent
MAX_EXPERT_COEF = 1000.0  # the expert term that much above PPO's own is imitation alone
MAX_SITUATIONS = 10**6  # label render: far more PNGs than anybody reviews
MAX_LABEL_INDEX = 10**9  # beyond any label file's length


def add_commands(sub: argparse._SubParsersAction) -> None:
    _add_all(sub)
    _add_label(sub)


class UsageError(Exception):
    """Bad input from the user: one line on stderr, exit code 2. Defined here, not in the
    `sli.train.cli` that catches it, so that `python -m sli.train.cli` catches the same class."""


def _usage(message: str) -> UsageError:
    return UsageError(message)


# ----- all -----


def _add_all(sub) -> None:
    p = sub.add_parser(
        "all",
        help="the whole pipeline: data, SLI, imitation, PPO, export (resumable)",
        description="Collect expert data with oracle beep labels, train the SLI module, the "
        "planner by behaviour cloning and DAgger, fine-tune it by PPO with SLI in the loop, "
        "and export both models. Rerunning with the same --out resumes.",
    )
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--smoke", action="store_true", help="tiny sizes (CI, minutes)")
    p.add_argument("--arch", choices=ARCH_CHOICES, default="compact")
    p.add_argument("--seed", type=integer(0, SEED_MAX), default=0)
    p.add_argument(
        "--workers",
        type=integer(1, MAX_WORKERS),
        help="simulation worker processes (default 2), or with --ray workers on the cluster "
        "(default: its CPUs)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="run data collection and PPO's environments on Ray: HOST:PORT of a head, auto, "
        "or local (needs the cluster extra)",
    )
    p.add_argument(
        "--ppo-iterations",
        type=integer(0, MAX_PPO_ITERATIONS),
        help="override the number of PPO iterations",
    )
    p.add_argument(
        "--ppo-silent-every",
        type=integer(0, MAX_SILENT_EVERY),
        metavar="K",
        help="every K-th PPO environment never beeps, so its planner must dodge on its own; "
        "0: the SLI beeps in every environment (default 2)",
    )
    p.add_argument(
        "--ppo-expert-coef",
        type=real(0.0, MAX_EXPERT_COEF),
        metavar="C",
        help="weight of an imitation term in PPO's actor loss: the planner's squared error "
        "against the privileged expert's command in the rollout's states (default 2; 0: "
        "plain PPO)",
    )
    p.add_argument(
        "--collect-episodes",
        type=integer(1, MAX_ROUND_EPISODES),
        help="expert episodes per scenario for imitation (default 150)",
    )
    p.add_argument(
        "--dagger-rounds", type=integer(0, MAX_DAGGER_ROUNDS), help="DAgger rounds (default 6)"
    )
    p.add_argument(
        "--sli-dagger-rounds",
        type=integer(0, MAX_SLI_DAGGER_ROUNDS),
        metavar="R",
        help="after PPO, train the SLI again in R rounds on the situations it meets beeping in "
        "the loop, labelled by the oracle, instead of once on oracle-beeping episodes "
        "(default 0)",
    )
    p.add_argument(
        "--sl-samples",
        type=integer(100, MAX_SL_SAMPLES),
        metavar="N",
        help="oracle-labelled situations per SLI training (default 10000)",
    )
    p.add_argument(
        "--oracle-wait-steps",
        type=integer(1, MAX_ORACLE_WAIT_STEPS),
        metavar="K",
        help="label a situation 'beep' only when the beep cannot wait K control steps (the "
        "oracle's quiet rollout beeps after K steps; default 3)",
    )
    p.add_argument(
        "--start",
        type=Path,
        metavar="CHECKPOINT",
        help="continue this checkpoint's planner by the DAgger rounds and keep its SLI, instead "
        "of behaviour cloning and SL (tools/checkpoint_from_onnx.py makes one of a model)",
    )
    p.set_defaults(func=_run_all)


def _run_all(args: argparse.Namespace, command: str) -> None:
    import dataclasses

    if args.out.exists() and not args.out.is_dir():
        raise _usage(f"{args.out}: not a directory")
    workers = _workers(args.workers, args.ray)
    from sli.train.pipeline import PipelineConfig, run_pipeline  # torch: after the checks

    config = PipelineConfig.smoke() if args.smoke else PipelineConfig()
    config = dataclasses.replace(
        config, arch=args.arch, seed=args.seed, workers=workers, ray=args.ray
    )
    ppo = config.ppo
    if args.ppo_iterations is not None:
        ppo = dataclasses.replace(ppo, iterations=args.ppo_iterations)
    if args.ppo_silent_every is not None:
        env = dataclasses.replace(ppo.env, silent_every=args.ppo_silent_every)
        ppo = dataclasses.replace(ppo, env=env)
    if args.ppo_expert_coef is not None:
        ppo = dataclasses.replace(ppo, expert_coef=args.ppo_expert_coef)
    config = dataclasses.replace(config, ppo=ppo)
    sizes = {
        "collect_episodes": args.collect_episodes,
        "dagger_rounds": args.dagger_rounds,
        "sli_dagger_rounds": args.sli_dagger_rounds,
        "sl_samples": args.sl_samples,
    }
    config = dataclasses.replace(config, **{k: v for k, v in sizes.items() if v is not None})
    if args.oracle_wait_steps is not None:
        oracle = dataclasses.replace(config.oracle, wait_steps=args.oracle_wait_steps)
        config = dataclasses.replace(config, oracle=oracle)
    if args.start is not None:
        from sli.models import CheckpointError, load_checkpoint

        try:
            load_checkpoint(args.start)
        except CheckpointError as exc:
            raise _usage(f"--start: {exc}") from None
        config = dataclasses.replace(config, start=str(args.start.resolve()))
    summary = run_pipeline(args.out, config, command)
    print(json.dumps({k: summary.get(k) for k in ("stages",)}, indent=1))


def _workers(count: int | None, ray: str | None) -> int:
    """The number of simulation workers; with --ray the cluster is joined now, so that an
    unreachable one stops the run before its first stage."""
    if ray is None:
        return count or 2
    from sli.train.cluster import connect

    return count or max(connect(ray, count), 1)


# ----- label -----


def _add_label(sub) -> None:
    p = sub.add_parser(
        "label",
        help="review and set SLI labels",
        description="Review SLI label files: class balance, one PNG per situation with a "
        "decisions CSV to edit, and applying edited decisions (source 'human').",
    )
    lsub = p.add_subparsers(dest="label_command", required=True, metavar="ACTION")
    s = lsub.add_parser("stats", help="class balance of a label file")
    s.add_argument("labels", type=Path)
    s.set_defaults(func=_run_stats)
    r = lsub.add_parser("render", help="PNGs of situations and a decisions.csv to edit")
    r.add_argument("labels", type=Path)
    r.add_argument("--out", type=Path, required=True, help="directory for the PNGs and CSV")
    r.add_argument(
        "--count",
        type=integer(1, MAX_SITUATIONS),
        default=50,
        help="how many situations (default 50)",
    )
    r.add_argument(
        "--start", type=integer(0, MAX_LABEL_INDEX), default=0, help="first index considered"
    )
    r.add_argument("--only", choices=("beep", "no_beep"), help="only situations with this label")
    r.set_defaults(func=_run_render)
    a = lsub.add_parser("apply", help="write reviewed decisions back into a label file")
    a.add_argument("labels", type=Path)
    a.add_argument("decisions", type=Path, help="CSV with header index,label")
    a.add_argument("-o", "--output", type=Path, help="file to write (default: in place)")
    a.set_defaults(func=_run_apply)


def _load(path: Path):
    from sli.train.labels import load_labels

    try:
        return load_labels(path)
    except DataError as e:
        raise _usage(str(e)) from None


def _run_stats(args: argparse.Namespace, command: str) -> None:
    from sli.train.labels import class_balance

    print(json.dumps(class_balance(_load(args.labels)), indent=1))


def _run_render(args: argparse.Namespace, command: str) -> None:
    from sli.train.labels import write_review

    columns = _load(args.labels)
    n = len(columns["label"])
    index = np.arange(args.start, n)
    if args.only is not None:
        want = 1 if args.only == "beep" else 0
        index = index[columns["label"][index] == want]
    index = index[: args.count]
    if len(index) == 0:
        raise _usage("no situation matches the selection")
    csv_path = write_review(columns, index, args.out)
    print(
        f"wrote {len(index)} situations to {args.out}; edit {csv_path} and run "
        f"'sli-train label apply {args.labels} {csv_path}'"
    )


def _run_apply(args: argparse.Namespace, command: str) -> None:
    from sli.train.labels import apply_decisions, read_decisions, save_labels

    columns = _load(args.labels)
    try:
        decisions = read_decisions(args.decisions, len(columns["label"]))
    except DataError as e:
        raise _usage(str(e)) from None
    updated, changed = apply_decisions(columns, decisions)
    out = args.output or args.labels
    save_labels(out, updated)
    print(f"applied {len(decisions)} decisions ({changed} labels changed) to {out}")
