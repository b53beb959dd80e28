"""Named architectures (`paper`, `compact`) and seeded construction of both networks."""

from __future__ import annotations

import torch

from sli.models.interaction import InteractionConfig, InteractionNet
from sli.models.planning import PlanningConfig, PlanningNet
from sli.spec import SPEC_V1, ObsSpec

ARCHS: dict[str, tuple[PlanningConfig, InteractionConfig]] = {
    "paper": (PlanningConfig.paper(), InteractionConfig.paper()),
    "compact": (PlanningConfig.compact(), InteractionConfig.compact()),
}


def build_networks(
    arch: str, seed: int, spec: ObsSpec = SPEC_V1
) -> tuple[PlanningNet, InteractionNet]:
    """Freshly initialised networks of a named architecture; the same seed gives the same
    weights, and the caller's global torch RNG is left untouched."""
    if arch not in ARCHS:
        raise ValueError(f"unknown arch {arch!r} (known: {', '.join(ARCHS)})")
    planning_cfg, interaction_cfg = ARCHS[arch]
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return PlanningNet(planning_cfg, spec), InteractionNet(interaction_cfg, spec)


def arch_name(planning: PlanningConfig, interaction: InteractionConfig) -> str:
    """The preset name these configs match, or "custom"."""
    for name, configs in ARCHS.items():
        if configs == (planning, interaction):
            return name
    return "custom"
