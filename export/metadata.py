"""The `metadata_props` an exported model carries (documented in docs/export.md)."""

from __future__ import annotations

import json

from sli.models import Checkpoint, code_version
from sli.spec import ObsSpec

ARCH = "sli.arch"
BATCH = "sli.batch"
CHECKPOINT_SHA256 = "sli.checkpoint_sha256"
EXPORTER = "sli.exporter"
NETWORKS = "sli.networks"
PROVENANCE = "sli.provenance"
QUANTIZATION = "sli.quantization"
CALIBRATION_SHA256 = "sli.calibration_sha256"
CALIBRATION_COUNT = "sli.calibration_count"
INT8_BEEP_AGREEMENT = "sli.int8_beep_agreement"
INT8_MAX_ACTION_ERROR = "sli.int8_max_action_error"


def model_metadata(checkpoint: Checkpoint, spec: ObsSpec, dynamic_batch: bool) -> dict[str, str]:
    """Entries every exported model has: the spec's own (sli.obs_spec, ...) and where it came
    from."""
    networks = {
        "planning": checkpoint.planner.config.to_dict(),
        "interaction": checkpoint.interaction.config.to_dict(),
    }
    return {
        **spec.to_metadata(),
        ARCH: checkpoint.arch,
        BATCH: "dynamic" if dynamic_batch else "1",
        CHECKPOINT_SHA256: checkpoint.sha256,
        EXPORTER: f"sli-export {code_version()}",
        NETWORKS: json.dumps(networks, sort_keys=True),
        PROVENANCE: json.dumps(checkpoint.provenance.to_dict(), sort_keys=True),
        QUANTIZATION: "none",
    }
