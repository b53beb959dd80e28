"""The checkpoint format: round trip, weights-only loading, atomic writes, and every refusal."""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import torch

from sli.models import (
    FORMAT_TAG,
    FORMAT_VERSION,
    CheckpointError,
    Provenance,
    build_networks,
    checkpoint_payload,
    load_checkpoint,
    make_provenance,
    save_checkpoint,
)
from sli.train.cli import main as train_main

PROVENANCE = Provenance("0.1.0+gtest", "pytest", 11, "2024-01-01T00:00:00+00:00", {"loss": 0.5})


@pytest.fixture(scope="module")
def payload() -> dict[str, Any]:
    return checkpoint_payload(*build_networks("compact", seed=11), PROVENANCE)


def test_round_trip_keeps_weights_configs_spec_and_provenance(tmp_path):
    planner, interaction = build_networks("compact", seed=11)
    path = tmp_path / "c.pt"
    save_checkpoint(path, planner, interaction, PROVENANCE)
    loaded = load_checkpoint(path)
    assert loaded.arch == "compact"
    assert loaded.provenance == PROVENANCE
    assert loaded.spec == planner.spec
    assert loaded.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    for original, restored in ((planner, loaded.planner), (interaction, loaded.interaction)):
        assert restored.config == original.config
        want, got = original.state_dict(), restored.state_dict()
        assert want.keys() == got.keys() and all(torch.equal(want[k], got[k]) for k in want)
    assert not loaded.planner.training


def test_saved_file_gets_the_umask_mode_not_a_private_temp_mode(tmp_path):
    previous = os.umask(0o022)
    try:
        save_checkpoint(tmp_path / "c.pt", *build_networks("compact", seed=0), PROVENANCE)
    finally:
        os.umask(previous)
    assert (tmp_path / "c.pt").stat().st_mode & 0o777 == 0o644


def test_file_is_plain_data_for_weights_only_loading(tmp_path):
    path = tmp_path / "c.pt"
    save_checkpoint(path, *build_networks("compact", seed=0), make_provenance("pytest", 0))
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == FORMAT_TAG and raw["version"] == FORMAT_VERSION
    assert raw["obs_spec"]["version"] == "v1"
    assert set(raw["provenance"]) == {"code_version", "command", "seed", "date", "metrics"}
    assert isinstance(raw["planning"]["state_dict"]["fc1.weight"], torch.Tensor)


def test_failed_save_leaves_the_previous_file_and_no_temporaries(tmp_path, monkeypatch):
    path = tmp_path / "c.pt"
    nets = build_networks("compact", seed=0)
    save_checkpoint(path, *nets, PROVENANCE)
    before = path.read_bytes()

    def broken_save(obj: object, f: Any) -> None:
        f.write(b"half a checkpoint")
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", broken_save)
    with pytest.raises(OSError, match="disk full"):
        save_checkpoint(path, *nets, PROVENANCE)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]


def test_malicious_pickle_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (Path.touch, (marker,))

    path = tmp_path / "evil.pt"
    torch.save({"format": FORMAT_TAG, "version": 1, "payload": Exploit()}, path)
    with pytest.raises(CheckpointError, match="could run code"):
        load_checkpoint(path)
    assert not marker.exists()


def _set(path: str, value: object) -> Callable[[dict], None]:
    """Mutation that sets payload[a][b]... = value (value None deletes)."""
    *parents, leaf = path.split("/")

    def mutate(d: dict) -> None:
        for key in parents:
            d = d[key]
        if value is None:
            del d[leaf]
        else:
            d[leaf] = value

    return mutate


def _nan(d: dict) -> None:
    d["planning"]["state_dict"]["fc2.weight"][3, 4] = float("nan")


def _inf(d: dict) -> None:
    d["interaction"]["state_dict"]["out.bias"][0] = float("inf")


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (_set("format", "something-else"), "wrong format tag 'something-else'"),
        (_set("format", None), "no format tag"),
        (_set("version", FORMAT_VERSION + 1), "newer than this code reads"),
        (_set("version", "1"), "invalid format version"),
        (_set("provenance", None), "missing keys: provenance"),
        (_set("interaction/state_dict", None), "missing keys: interaction.state_dict"),
        (_set("planning/state_dict/fc3.bias", None), "missing keys: planning.fc3.bias"),
        (_set("planning/state_dict/extra", torch.zeros(1)), "unexpected keys: planning.extra"),
        (_set("planning/state_dict/fc1.weight", torch.zeros(128, 1000)), "shape"),
        (_set("planning/config/fc_widths", [10**6, 10**6, 10**6]), "shape"),  # no huge alloc
        (_set("interaction/config/fc_width", "wide"), "interaction.config"),
        (_set("planning/state_dict/log_std", torch.zeros(2, dtype=torch.int64)), "dtype"),
        (_nan, "planning.fc2.weight holds 1 NaN/Inf"),
        (_inf, "interaction.out.bias holds 1 NaN/Inf"),
        (_set("obs_spec/version", "v9"), "unknown obs spec 'v9'"),
        (_set("obs_spec/resolution", 0.1), "differs in: resolution"),
        (_set("provenance/seed", "eleven"), "provenance.seed"),
        (_set("provenance/metrics", {"loss": "low"}), "provenance.metrics"),
        (_set("format", torch.ones(2)), "wrong format tag tensor"),
        (_set("obs_spec/map_size", torch.ones(3)), "malformed checkpoint"),
    ],
)
def test_invalid_checkpoints_are_refused_with_a_reason(tmp_path, payload, mutate, message):
    bad = _deep_copy(payload)
    mutate(bad)
    path = tmp_path / "bad.pt"
    torch.save(bad, path)
    with pytest.raises(CheckpointError, match=message) as error:
        load_checkpoint(path)
    assert str(error.value).startswith(str(path)) and "\n" not in str(error.value)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "no such file"),
        (b"", "not a checkpoint"),
        (b"plain text, not torch", "not a checkpoint"),
        (b"PK\x03\x04 truncated zip", "not a checkpoint"),
    ],
)
def test_files_that_are_not_checkpoints(tmp_path, content, message):
    path = tmp_path / "x.pt"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(CheckpointError, match=message):
        load_checkpoint(path)


def test_non_dict_and_directory(tmp_path):
    path = tmp_path / "list.pt"
    torch.save([1, 2, 3], path)
    with pytest.raises(CheckpointError, match="no format tag"):
        load_checkpoint(path)
    with pytest.raises(CheckpointError, match="cannot read"):
        load_checkpoint(tmp_path)


def test_sli_train_init_is_deterministic_per_seed(tmp_path, capsys):
    paths = [tmp_path / name for name in ("a.pt", "b.pt", "c.pt")]
    for path, seed in zip(paths, (5, 5, 6), strict=True):
        assert train_main(["init", "--arch", "compact", "--seed", str(seed), "-o", str(path)]) == 0
    a, b, c = (load_checkpoint(p) for p in paths)
    assert "wrote" in capsys.readouterr().out
    assert a.provenance.seed == 5 and "sli-train init" in a.provenance.command
    sa, sb, sc = (x.planner.state_dict() for x in (a, b, c))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not torch.equal(sa["fc1.weight"], sc["fc1.weight"])


def test_sli_train_init_refuses_a_missing_directory(tmp_path, capsys):
    assert train_main(["init", "-o", str(tmp_path / "no" / "c.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err


def _deep_copy(d: object) -> object:
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d.clone() if isinstance(d, torch.Tensor) else d
