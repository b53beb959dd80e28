"""Read an exported model's weights back into a training checkpoint, to train it further.

    .venv/bin/python tools/checkpoint_from_onnx.py MODEL.onnx -o CHECKPOINT.pt

The ONNX file of `sli-export` keeps both networks' weights under their torch names and their
widths in its metadata (`sli.networks`); this rebuilds the networks and loads those weights.
What an exported model does not hold starts fresh: the planner's value head and exploration
std, which PPO replaces before it uses them. An interaction network exported before it had the
distance channel gets that channel with zero weights, which leaves its decisions unchanged.
The checkpoint is written only if the rebuilt networks give the ONNX model's outputs on the
export's verification probes (onnxruntime against torch, within the export's tolerance).
Exit 2 with one line on any problem.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import onnx
import torch
from onnx import numpy_helper

from sli.export.metadata import NETWORKS
from sli.export.probes import verification_probes
from sli.export.verify import TOLERANCE, make_session, parity, run_session, run_torch
from sli.models import (
    FusedPolicy,
    InteractionConfig,
    InteractionNet,
    PlanningConfig,
    PlanningNet,
    make_provenance,
    save_checkpoint,
)

NOT_EXPORTED = {"value_head.weight", "value_head.bias", "log_std"}
DISTANCE_INPUT = "convs.0.weight"  # the first convolution: 3 pedestrian channels + distance


class Refused(Exception):
    """The model cannot be read back; the message says why in one line."""


def _weights(model: onnx.ModelProto, prefix: str) -> dict[str, torch.Tensor]:
    return {
        i.name[len(prefix) :]: torch.from_numpy(numpy_helper.to_array(i).copy())
        for i in model.graph.initializer
        if i.name.startswith(prefix)
    }


def _load(net: torch.nn.Module, weights: dict[str, torch.Tensor], name: str, optional: set[str]):
    state = net.state_dict()
    missing = set(state) - set(weights) - optional
    if missing:
        raise Refused(f"the model has no {name} weight {sorted(missing)[0]}")
    for key, value in weights.items():
        if key not in state:
            continue  # a constant the exporter folded, not a parameter
        if key == DISTANCE_INPUT and value.shape[1] + 1 == state[key].shape[1]:
            value = torch.cat((value, value.new_zeros(value.shape[0], 1, *value.shape[2:])), 1)
        if value.shape != state[key].shape:
            raise Refused(
                f"{name} weight {key} is {list(value.shape)}, not {list(state[key].shape)}"
            )
        state[key] = value
    net.load_state_dict(state)


def rebuild(model_bytes: bytes) -> FusedPolicy:
    """Both networks of an exported model, verified against onnxruntime."""
    try:
        model = onnx.load_from_string(model_bytes)
    except Exception as e:  # onnx raises several types on a damaged file
        raise Refused(f"not an ONNX model ({type(e).__name__})") from None
    meta = {p.key: p.value for p in model.metadata_props}
    if NETWORKS not in meta:
        raise Refused(f"no {NETWORKS} metadata: not a model of sli-export")
    try:
        networks = json.loads(meta[NETWORKS])
        planner = PlanningNet(PlanningConfig.from_dict(networks["planning"]))
        interaction = InteractionNet(InteractionConfig.from_dict(networks["interaction"]))
    except (ValueError, KeyError, TypeError) as e:
        raise Refused(f"{NETWORKS} metadata: {e}") from None
    _load(planner, _weights(model, "planner."), "planner", NOT_EXPORTED)
    _load(interaction, _weights(model, "interaction."), "interaction", set())
    policy = FusedPolicy(planner, interaction).eval()
    probes = verification_probes()
    gap = parity(run_session(make_session(model_bytes), probes), run_torch(policy, probes))
    if not gap.within(TOLERANCE):
        raise Refused(
            f"rebuilt networks differ from the model: |Δaction| {gap.action_error:.2e}, "
            f"|Δbeep| {gap.beep_error:.2e} (tolerance {TOLERANCE:g})"
        )
    return policy


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True)
    args = ap.parse_args(argv)
    try:
        data = args.model.read_bytes()
    except OSError as e:
        print(f"checkpoint_from_onnx: {args.model}: {e.strerror}", file=sys.stderr)
        return 2
    try:
        policy = rebuild(data)
    except Refused as e:
        print(f"checkpoint_from_onnx: {args.model}: {e}", file=sys.stderr)
        return 2
    source = hashlib.sha256(data).hexdigest()
    command = f"tools/checkpoint_from_onnx.py {args.model} (sha256 {source})"
    save_checkpoint(args.output, policy.planner, policy.interaction, make_provenance(command, 0))
    print(f"wrote {args.output} from {args.model} (sha256 {source[:12]}…), outputs verified")
    return 0


if __name__ == "__main__":
    sys.exit(main())
