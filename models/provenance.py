"""Where a checkpoint came from: code version, command line, seed, date, metrics."""

from __future__ import annotations

import datetime
import importlib.metadata
import subprocess
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

_REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Provenance:
    code_version: str
    command: str
    seed: int
    date: str  # ISO 8601, UTC
    metrics: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: object) -> Provenance:
        """Raises ValueError naming the first missing or ill-typed entry."""
        if not isinstance(d, dict):
            raise ValueError("provenance must be a dict")
        for key, kind in (("code_version", str), ("command", str), ("date", str)):
            if not isinstance(d.get(key), kind):
                raise ValueError(f"provenance.{key} is missing or not a {kind.__name__}")
        seed = d.get("seed")
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise ValueError("provenance.seed is missing or not an int")
        metrics = d.get("metrics")
        if not isinstance(metrics, dict) or not all(
            isinstance(k, str) and isinstance(v, int | float) and not isinstance(v, bool)
            for k, v in metrics.items()
        ):
            raise ValueError("provenance.metrics must map names to numbers")
        return cls(d["code_version"], d["command"], seed, d["date"], dict(metrics))


def code_version() -> str:
    """Package version, plus the git commit (and `.dirty`) when running from a checkout."""
    version = importlib.metadata.version("sli-runtime")
    try:
        sha = _git("rev-parse", "--short=12", "HEAD")
        dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return version
    return f"{version}+g{sha}{'.dirty' if dirty else ''}"


def make_provenance(command: str, seed: int, metrics: dict[str, float] | None = None) -> Provenance:
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    return Provenance(code_version(), command, seed, now, dict(metrics or {}))


def _git(*args: str) -> str:
    out = subprocess.run(
        ["git", "-C", str(_REPO), *args], capture_output=True, text=True, timeout=5, check=True
    )
    return out.stdout.strip()
