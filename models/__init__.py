"""Torch networks of the paper (planner, SLI interaction head, fused inference module) and the
checkpoint format shared by training and export."""

from sli.models.arch import ARCHS, arch_name, build_networks
from sli.models.checkpoint import (
    FORMAT_TAG,
    FORMAT_VERSION,
    Checkpoint,
    CheckpointError,
    checkpoint_payload,
    load_checkpoint,
    save_checkpoint,
)
from sli.models.fused import FusedPolicy
from sli.models.interaction import BEEP_CLASS, InteractionConfig, InteractionNet
from sli.models.planning import ACTION_DIM, PlanningConfig, PlanningNet
from sli.models.provenance import Provenance, code_version, make_provenance

__all__ = [
    "ACTION_DIM",
    "ARCHS",
    "BEEP_CLASS",
    "FORMAT_TAG",
    "FORMAT_VERSION",
    "Checkpoint",
    "CheckpointError",
    "FusedPolicy",
    "InteractionConfig",
    "InteractionNet",
    "PlanningConfig",
    "PlanningNet",
    "Provenance",
    "arch_name",
    "build_networks",
    "checkpoint_payload",
    "code_version",
    "load_checkpoint",
    "make_provenance",
    "save_checkpoint",
]
