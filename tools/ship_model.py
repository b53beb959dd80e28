"""Make a training run's exported model the package's default, with its provenance file.

    .venv/bin/python tools/ship_model.py RUN_DIR [--stage imitation|ppo|final]
                                         [--table TABLE.json] [--into DIR]

RUN_DIR is an `sli-train all --out RUN_DIR` directory. The model is loaded by the runtime's
policy loader first (a model the robot would refuse is never shipped); then `default.onnx` and
`default.json` (sha256, stage, command, stage times, SL metrics, label balance, and the
`sli-eval --table --json` aggregates when given) are replaced atomically in `runtime/models/`
(or `--into DIR`). MODEL_CARD.md is written by hand from the same figures.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from sli.runtime.policy import Policy, PolicyError

MODELS = Path(__file__).resolve().parent.parent / "runtime" / "models"


@dataclass(frozen=True)
class Stage:
    sl: str  # the summary entry of the SL training that made the model's SLI
    ppo: bool  # whether its planner went through PPO


STAGES = {
    "imitation": Stage(sl="sl", ppo=False),
    "ppo": Stage(sl="sl", ppo=True),
    # The final model's SLI was trained again, on the PPO planner's situations (by the last
    # SLI DAgger round, `sl_ppo{R}`, when the run had R of them).
    "final": Stage(sl="sl_ppo", ppo=True),
}


def provenance(run: Path, stage: str, policy: Policy, table: Path | None) -> dict:
    summary = json.loads((run / "summary.json").read_text())
    config = summary["config"]
    sl, ppo = STAGES[stage].sl, STAGES[stage].ppo
    rounds = config.get("sli_dagger_rounds", 0)
    if stage == "final" and rounds:
        sl = f"{sl}{rounds}"
    doc = {
        "file_sha256": policy.metadata["file_sha256"],
        "stage": stage,
        "command": summary["command"],
        "seed": config["seed"],
        "arch": config["arch"],
        "stages_seconds": {k: v["seconds"] for k, v in summary["stages"].items()},
        # None where the SLI came with a start checkpoint (`sli-train all --start`).
        "sl_held_out": summary[sl].get("test"),
        "label_balance": summary[sl].get("balance"),
        "sli_kept_from": summary[sl].get("kept_from"),
        "ppo": summary.get("ppo") if ppo else None,
        "model_card": "MODEL_CARD.md",
    }
    if ppo:
        # A resumed PPO stage times its last call only; its log has every iteration's time.
        with open(run / "ppo_log.csv", newline="") as f:
            wall = sum(float(row["wall_s"]) for row in csv.DictReader(f))
        doc["stages_seconds"]["ppo"] = round(wall, 1)
    if table is not None:
        runs = json.loads(table.read_text())["table"]
        doc["table_ii"] = [
            {
                "scenario": r["scenario"],
                "planner": r["planner"],
                "interaction": r["interaction"],
                **r["aggregate"],
            }
            for r in runs
        ]
    return doc


def replace(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    write(tmp)
    os.replace(tmp, path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="an sli-train all output directory")
    parser.add_argument("--stage", choices=tuple(STAGES), default="imitation")
    parser.add_argument("--table", type=Path, help="sli-eval --table --json output")
    parser.add_argument("--into", type=Path, default=MODELS, help="default: runtime/models")
    args = parser.parse_args()
    model = args.run / f"model_{args.stage}.onnx"
    try:
        policy = Policy.load(model)
        doc = provenance(args.run, args.stage, policy, args.table)
    except (OSError, KeyError, ValueError, PolicyError) as e:
        print(f"ship_model: error: {e}", file=sys.stderr)
        return 2
    replace(args.into / "default.onnx", lambda tmp: shutil.copyfile(model, tmp))
    replace(
        args.into / "default.json", lambda tmp: tmp.write_text(json.dumps(doc, indent=1) + "\n")
    )
    print(f"shipped {model} ({model.stat().st_size} bytes, sha256 {doc['file_sha256'][:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
