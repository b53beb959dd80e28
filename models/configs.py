"""Network configs as frozen dataclasses that round-trip through plain dicts.

Checkpoints must load with `torch.load(weights_only=True)`, so configs are stored as dicts of
ints, floats and lists; `from_dict` is strict (exact keys, right types) because a checkpoint may
come from anywhere.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Self


class DictConfig:
    """Mixin for frozen dataclasses whose fields are int, float or tuple[int, ...]."""

    def to_dict(self) -> dict[str, Any]:
        return {
            f.name: list(v) if isinstance(v := getattr(self, f.name), tuple) else v
            for f in dataclasses.fields(self)  # type: ignore[arg-type]
        }

    @classmethod
    def from_dict(cls, d: object) -> Self:
        """Raises ValueError naming the first key that is missing, unknown or ill-typed."""
        if not isinstance(d, dict):
            raise ValueError(f"{cls.__name__} must be a dict, got {type(d).__name__}")
        fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        if missing := sorted(fields.keys() - d.keys()):
            raise ValueError(f"{cls.__name__} lacks {', '.join(missing)}")
        if unknown := sorted(d.keys() - fields.keys()):
            raise ValueError(f"{cls.__name__} has unknown keys {', '.join(map(str, unknown))}")
        values: dict[str, Any] = {}
        for name, f in fields.items():
            default, value = f.default, d[name]
            if isinstance(default, tuple):
                ok = isinstance(value, list | tuple) and all(_is_int(v) for v in value)
                values[name] = tuple(value) if ok else None
            elif isinstance(default, float):
                ok = isinstance(value, int | float) and not isinstance(value, bool)
                values[name] = float(value) if ok else None
            else:
                ok = _is_int(value)
                values[name] = value
            if not ok:
                raise ValueError(f"{cls.__name__}.{name} has an invalid value {value!r}")
        return cls(**values)


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)
