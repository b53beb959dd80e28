"""`sli-train`: training entry points, one subcommand per stage.

`init` writes an untrained, seeded checkpoint so that export, the runtime and the tests can be
exercised before any training has run; `all` (the training pipeline) and `label` (reviewing SLI
labels) are registered from `sli.train.commands`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from sli.options.numbers import SEED_MAX, integer
from sli.options.parser import OneLineParser
from sli.train.cluster import ClusterUnavailable, exit_now
from sli.train.commands import ARCH_CHOICES, UsageError, add_commands
from sli.train.legs import add_legs_command
from sli.train.processes import WorkerLost


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="sli-train", description="Train the planning and interaction networks."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_init(sub)
    add_commands(sub)
    add_legs_command(sub)
    return parser


def _add_init(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "init",
        help="write an untrained, seeded checkpoint",
        description="Write an untrained checkpoint: the same --arch and --seed always give the "
        "same weights. Use it to test export and the runtime before training.",
    )
    p.add_argument(
        "--arch", choices=ARCH_CHOICES, default="compact", help="network widths (default: compact)"
    )
    p.add_argument(
        "--seed",
        type=integer(0, SEED_MAX),
        default=0,
        help=f"initialisation seed in [0, {SEED_MAX}] (default 0)",
    )
    p.add_argument("-o", "--output", type=Path, required=True, help="checkpoint file to write")
    p.set_defaults(func=_run_init)


def _run_init(args: argparse.Namespace, command: str) -> None:
    from sli.models import build_networks, make_provenance, save_checkpoint

    out: Path = args.output
    if not out.parent.is_dir():
        raise UsageError(f"{out}: directory {out.parent} does not exist")
    planner, interaction = build_networks(args.arch, args.seed)
    save_checkpoint(out, planner, interaction, make_provenance(command, args.seed))
    print(f"wrote {out} ({args.arch}, seed {args.seed}, untrained)")


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        args.func(args, shlex.join(["sli-train", *argv]))
    except UsageError as e:
        print(f"sli-train: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"sli-train: error: {e.filename or ''}: {e.strerror}", file=sys.stderr)
        return 2
    except ClusterUnavailable as e:
        print(f"sli-train: error: {e}", file=sys.stderr)
        if e.stuck:
            exit_now(2)
        return 2
    except WorkerLost as e:
        print(f"sli-train: error: {e}; rerun with the same --out to resume", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
