"""Checkpoints: atomic writes, weights-only loading, clear errors, RNG round trips, lookup."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from mpr import checkpoint as ck
from mpr.errors import TrainingError


def payload(value: float) -> dict:
    return {"recipe": {"name": "x", "seed": 0}, "model": {"w": torch.full((3,), value)},
            "epoch": 1, "rng": ck.capture_rng(), "history": [{"epoch": 1.0}]}


def test_round_trip_is_weights_only(tmp_path: Path) -> None:
    path = ck.save_checkpoint(tmp_path / "a" / "last.pt", payload(1.0))
    doc = torch.load(path, weights_only=True)
    assert doc["format"] == ck.FORMAT and doc["version"] == ck.VERSION
    assert torch.equal(ck.load_checkpoint(path)["model"]["w"], torch.ones(3))


def test_a_failed_write_leaves_the_previous_checkpoint(tmp_path: Path, monkeypatch) -> None:
    path = ck.save_checkpoint(tmp_path / "last.pt", payload(1.0))

    def dies_midway(obj, fh, *args, **kwargs):
        fh.write(b"partial bytes")
        raise KeyboardInterrupt

    monkeypatch.setattr(ck.torch, "save", dies_midway)
    with pytest.raises(KeyboardInterrupt):
        ck.save_checkpoint(path, payload(2.0))
    assert torch.equal(ck.load_checkpoint(path)["model"]["w"], torch.ones(3))
    assert [p.name for p in tmp_path.iterdir()] == ["last.pt"]  # no temp file left


def test_errors_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(TrainingError, match="checkpoint not found"):
        ck.load_checkpoint(tmp_path / "missing.pt")
    foreign = tmp_path / "foreign.pt"
    torch.save({"state_dict": {}, "epoch": 3}, foreign)
    with pytest.raises(TrainingError, match=r"foreign.pt: not an mpr checkpoint"):
        ck.load_checkpoint(foreign)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(TrainingError, match="garbage.pt: not a readable mpr checkpoint"):
        ck.load_checkpoint(garbage)
    newer = tmp_path / "newer.pt"
    ck.save_checkpoint(newer, {**payload(1.0), "version": 99})
    with pytest.raises(TrainingError, match="newer than this mpr reads"):
        ck.load_checkpoint(newer)


def test_rng_states_round_trip(tmp_path: Path) -> None:
    random.seed(3), np.random.seed(3), torch.manual_seed(3)
    path = ck.save_checkpoint(tmp_path / "r.pt", payload(0.0))
    expected = (random.random(), np.random.rand(), torch.rand(1).item())
    random.seed(9), np.random.seed(9), torch.manual_seed(9)
    ck.restore_rng(ck.load_checkpoint(path)["rng"])
    assert (random.random(), np.random.rand(), torch.rand(1).item()) == expected


def test_resolve_from_file_run_dir_and_run_id(tmp_path: Path) -> None:
    run_dir = tmp_path / "runs" / "exp" / "abc123"
    last = ck.save_checkpoint(run_dir / ck.CHECKPOINT_DIR / ck.LAST, payload(1.0))
    assert ck.resolve_checkpoint(last) == last
    assert ck.resolve_checkpoint(run_dir) == last
    assert ck.resolve_checkpoint("abc123", tmp_path / "runs") == last
    with pytest.raises(TrainingError, match="nope: no checkpoint found"):
        ck.resolve_checkpoint("nope", tmp_path / "runs")
