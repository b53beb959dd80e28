"""Fused torch policy -> ONNX graph, and the `metadata_props` that describe it.

The graph comes from the torch.export-based exporter (`dynamo=True`), the default and the
maintained path in torch 2.13; the TorchScript exporter (`dynamo=False`) still works here but
warns that it will be removed. Opset 18 is the exporter's native opset: asking for 17 triggers
a version conversion that the exporter itself flags as possibly unsuccessful.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator, Mapping, Sequence

import onnx
import torch

from sli.models import FusedPolicy
from sli.spec import INPUT_NAMES, OUTPUT_NAMES, ObsSpec

OPSET = 18


def export_fused(
    policy: FusedPolicy, spec: ObsSpec, dynamic_batch: bool = False
) -> onnx.ModelProto:
    """The fused policy as an ONNX model: inputs/outputs named as spec v1, batch fixed at 1
    unless `dynamic_batch` (then dimension 0 is the symbolic `batch`)."""
    # A symbolic batch needs an example batch above 1, which the tracer would specialise.
    batch = 2 if dynamic_batch else 1
    example = tuple(
        torch.zeros(batch, *shape[1:])
        for shape in (spec.sensor_shape, spec.ped_shape, spec.goal_shape)
    )
    return export_graph(policy, example, INPUT_NAMES, OUTPUT_NAMES, dynamic_batch)


def export_graph(
    module: torch.nn.Module,
    example: tuple[torch.Tensor, ...],
    input_names: Sequence[str],
    output_names: Sequence[str],
    dynamic_batch: bool,
    optimize: bool = True,
) -> onnx.ModelProto:
    """`module` (in eval mode) traced on `example` by the dynamo exporter at OPSET, quietly;
    dimension 0 of every input is the symbolic `batch` if `dynamic_batch` (the example's batch
    must then be above 1). `optimize=False` keeps the exporter's graph optimiser off, so every
    weight stays an initializer named as its torch parameter."""
    dynamic_shapes = None
    if dynamic_batch:
        dim = torch.export.Dim("batch")
        dynamic_shapes = tuple({0: dim} for _ in input_names)
    with quiet_exporter(), torch.no_grad():
        program = torch.onnx.export(
            module.eval(),
            example,
            input_names=list(input_names),
            output_names=list(output_names),
            opset_version=OPSET,
            dynamo=True,
            dynamic_shapes=dynamic_shapes,
            optimize=optimize,
            verbose=False,
        )
    return program.model_proto


def set_metadata(model: onnx.ModelProto, entries: Mapping[str, str]) -> None:
    """Add or overwrite `metadata_props` entries, keeping every other existing entry
    (onnx.helper.set_model_props would drop them)."""
    existing = {p.key: p for p in model.metadata_props}
    for key, value in entries.items():
        if not isinstance(value, str):
            raise TypeError(f"metadata value for {key} must be a str")
        if key in existing:
            existing[key].value = value
        else:
            model.metadata_props.add(key=key, value=value)


def get_metadata(model: onnx.ModelProto) -> dict[str, str]:
    return {p.key: p.value for p in model.metadata_props}


@contextlib.contextmanager
def quiet_exporter() -> Iterator[None]:
    # The exporter logs optional-dependency notices (torchvision) and deprecation warnings from
    # torch internals; none of it concerns the user of sli-export.
    loggers = [logging.getLogger(name) for name in ("torch.onnx", "torch.export", "torch._export")]
    levels = [lg.level for lg in loggers]
    try:
        for lg in loggers:
            lg.setLevel(logging.ERROR)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)
