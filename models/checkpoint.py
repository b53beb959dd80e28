"""The checkpoint format: one `torch.save` file that training writes and export reads.

Layout (every value a tensor, dict, list, str, int or float, so that
`torch.load(..., weights_only=True)` reads it and a stranger's file cannot run code)::

    {
      "format": "sli-checkpoint",
      "version": 1,
      "planning":    {"config": PlanningConfig dict,    "state_dict": {name: tensor}},
      "interaction": {"config": InteractionConfig dict, "state_dict": {name: tensor}},
      "obs_spec": dataclasses.asdict(ObsSpec),
      "provenance": {"code_version", "command", "seed", "date", "metrics"},
    }

`load_checkpoint` checks all of it and raises `CheckpointError` naming the first problem.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import os
import pickle
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from sli.models.arch import arch_name
from sli.models.atomic import atomic_write
from sli.models.fused import FusedPolicy
from sli.models.interaction import InteractionConfig, InteractionNet
from sli.models.planning import PlanningConfig, PlanningNet
from sli.models.provenance import Provenance
from sli.spec import SPEC_V1, ObsSpec

FORMAT_TAG = "sli-checkpoint"
FORMAT_VERSION = 1
KNOWN_SPECS: dict[str, ObsSpec] = {SPEC_V1.version: SPEC_V1}
_TOP_LEVEL_KEYS = ("planning", "interaction", "obs_spec", "provenance")


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message says why in one line."""


@dataclass(frozen=True)
class Checkpoint:
    planner: PlanningNet
    interaction: InteractionNet
    spec: ObsSpec
    provenance: Provenance
    sha256: str  # of the file's bytes as loaded

    @property
    def arch(self) -> str:
        return arch_name(self.planner.config, self.interaction.config)

    def fused(self) -> FusedPolicy:
        """The inference module, in eval mode."""
        return FusedPolicy(self.planner, self.interaction).eval()


def checkpoint_payload(
    planner: PlanningNet, interaction: InteractionNet, provenance: Provenance
) -> dict[str, Any]:
    """The dict that `save_checkpoint` writes (plain containers and tensors only)."""
    if planner.spec != interaction.spec:
        raise ValueError("planner and interaction networks were built for different specs")
    return {
        "format": FORMAT_TAG,
        "version": FORMAT_VERSION,
        "planning": _network_entry(planner),
        "interaction": _network_entry(interaction),
        "obs_spec": dataclasses.asdict(planner.spec),
        "provenance": provenance.to_dict(),
    }


def save_checkpoint(
    path: str | os.PathLike[str],
    planner: PlanningNet,
    interaction: InteractionNet,
    provenance: Provenance,
) -> None:
    """Write atomically: the file at `path` is either the old one or the complete new one."""
    payload = checkpoint_payload(planner, interaction, provenance)
    with atomic_write(path) as f:
        torch.save(payload, f)


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Load and validate; raises CheckpointError (never anything else for a bad file)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such file") from None
    except OSError as e:
        raise CheckpointError(f"{path}: cannot read ({e.strerror})") from None
    try:
        payload = _torch_load(data)
        planner, interaction, spec, provenance = _parse(payload)
    except CheckpointError as e:
        raise CheckpointError(f"{path}: {e}") from None
    except Exception as e:  # a value of a type no check anticipated (e.g. a tensor as a tag)
        detail = (str(e).strip().splitlines() or [""])[0]
        raise CheckpointError(
            f"{path}: malformed checkpoint ({type(e).__name__}: {detail})"
        ) from None
    return Checkpoint(planner, interaction, spec, provenance, hashlib.sha256(data).hexdigest())


def _network_entry(net: PlanningNet | InteractionNet) -> dict[str, Any]:
    state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
    return {"config": net.config.to_dict(), "state_dict": state}


def _torch_load(data: bytes) -> object:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # protocol notices are not the user's problem
            return torch.load(io.BytesIO(data), weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as e:
        # The weights-only unpickler names the class or function it blocked as a GLOBAL; any
        # other unpickling failure means the bytes are not a pickle of plain data at all.
        if "global" in str(e).lower():
            raise CheckpointError(
                "refused: holds objects other than tensors and plain containers "
                "(loading it could run code)"
            ) from None
        raise CheckpointError("not a checkpoint (not a torch.save file)") from None
    except Exception as e:  # torch.load raises many types on arbitrary bytes
        kind = type(e).__name__
        raise CheckpointError(f"not a checkpoint (not a torch.save file: {kind})") from None


def _parse(payload: object) -> tuple[PlanningNet, InteractionNet, ObsSpec, Provenance]:
    if not isinstance(payload, dict) or "format" not in payload:
        raise CheckpointError("not an sli checkpoint (no format tag)")
    if payload["format"] != FORMAT_TAG:
        raise CheckpointError(f"wrong format tag {payload['format']!r} (expected {FORMAT_TAG!r})")
    version = payload.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise CheckpointError(f"invalid format version {version!r}")
    if version > FORMAT_VERSION:
        raise CheckpointError(
            f"format version {version} is newer than this code reads (up to {FORMAT_VERSION})"
        )
    if missing := [k for k in _TOP_LEVEL_KEYS if k not in payload]:
        raise CheckpointError(f"missing keys: {', '.join(missing)}")
    spec = _parse_spec(payload["obs_spec"])
    planning_cfg, planning_state = _parse_entry(payload, "planning", PlanningConfig)
    interaction_cfg, interaction_state = _parse_entry(payload, "interaction", InteractionConfig)
    try:
        provenance = Provenance.from_dict(payload["provenance"])
    except ValueError as e:
        raise CheckpointError(str(e)) from None
    _check_state("planning", PlanningNet, planning_cfg, spec, planning_state)
    _check_state("interaction", InteractionNet, interaction_cfg, spec, interaction_state)
    planner = PlanningNet(planning_cfg, spec)
    planner.load_state_dict({k: v.float() for k, v in planning_state.items()})
    interaction = InteractionNet(interaction_cfg, spec)
    interaction.load_state_dict({k: v.float() for k, v in interaction_state.items()})
    return planner.eval(), interaction.eval(), spec, provenance


def _parse_spec(d: object) -> ObsSpec:
    if not isinstance(d, dict) or not isinstance(d.get("version"), str):
        raise CheckpointError("obs_spec is not a spec (no version)")
    known = KNOWN_SPECS.get(d["version"])
    if known is None:
        raise CheckpointError(
            f"unknown obs spec {d['version']!r} (known: {', '.join(KNOWN_SPECS)})"
        )
    expected = dataclasses.asdict(known)
    if d != expected:
        diff = sorted(k for k in expected.keys() | d.keys() if d.get(k) != expected.get(k))
        raise CheckpointError(
            f"obs_spec claims {known.version} but differs in: {', '.join(map(str, diff))}"
        )
    return known


def _parse_entry(
    payload: dict[str, Any], name: str, config_cls: type[PlanningConfig] | type[InteractionConfig]
) -> tuple[Any, dict[str, torch.Tensor]]:
    entry = payload[name]
    if not isinstance(entry, dict):
        raise CheckpointError(f"{name} is not a dict")
    if missing := [k for k in ("config", "state_dict") if k not in entry]:
        raise CheckpointError(f"missing keys: {', '.join(f'{name}.{k}' for k in missing)}")
    try:
        config = config_cls.from_dict(entry["config"])
    except (ValueError, TypeError) as e:
        raise CheckpointError(f"{name}.config: {e}") from None
    state = entry["state_dict"]
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise CheckpointError(f"{name}.state_dict must map names to tensors")
    return config, state


def _check_state(
    name: str, net_cls: type[nn.Module], config: Any, spec: ObsSpec, state: dict[str, torch.Tensor]
) -> None:
    # Shapes come from a network built on the meta device: a config asking for absurd widths
    # costs nothing until the file's own tensors have been shown to match it.
    with torch.device("meta"):
        expected = net_cls(config, spec).state_dict()
    if missing := sorted(expected.keys() - state.keys()):
        raise CheckpointError(f"missing keys: {', '.join(f'{name}.{k}' for k in missing)}")
    if unexpected := sorted(state.keys() - expected.keys()):
        raise CheckpointError(f"unexpected keys: {', '.join(f'{name}.{k}' for k in unexpected)}")
    for key, want in expected.items():
        got = state[key]
        if got.shape != want.shape:
            raise CheckpointError(
                f"{name}.{key} has shape {list(got.shape)}, config needs {list(want.shape)}"
            )
        if not got.is_floating_point():
            raise CheckpointError(f"{name}.{key} has dtype {got.dtype}, expected floating point")
        if not torch.isfinite(got).all():
            bad = int((~torch.isfinite(got)).sum())
            raise CheckpointError(f"{name}.{key} holds {bad} NaN/Inf values")
