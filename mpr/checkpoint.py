"""mpr checkpoints: plain ``torch.save`` dicts that load with ``torch.load(weights_only=True)``.

Every checkpoint holds ``format``, ``version``, the resolved ``recipe`` (a plain dict), the
``model`` state dict and ``epoch`` (completed epochs). Training checkpoints add ``optimizer``,
``scheduler``, ``rng``, ``run_id``, ``history`` and, when written in the middle of an epoch,
``position`` (where in the epoch to go on). Writes are atomic: a temporary file in the same
folder is fsynced and then renamed over the target, so a kill during the write leaves the
previous checkpoint intact.
"""

from __future__ import annotations

import contextlib
import os
import random
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .errors import TrainingError

FORMAT = "mpr-checkpoint"
VERSION = 1
LAST = "last.pt"
CHECKPOINT_DIR = "checkpoints"


def epoch_filename(epoch: int) -> str:
    return f"epoch_{epoch:03d}.pt"


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every platform can open a directory
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def save_checkpoint(path: str | Path, payload: Mapping[str, Any]) -> Path:
    """Write ``payload`` (plus ``format``/``version``) to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "version": VERSION, **payload}
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(doc, fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read an mpr checkpoint (``weights_only=True``); raises ``TrainingError`` if unusable."""
    path = Path(path)
    if not path.is_file():
        raise TrainingError(f"{path}: checkpoint not found")
    try:
        doc = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:
        raise TrainingError(
            f"{path}: not a readable mpr checkpoint ({type(exc).__name__}: {exc}); mpr "
            "checkpoints load with torch.load(weights_only=True), foreign ones need "
            "`mpr model convert`"
        ) from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise TrainingError(
            f"{path}: not an mpr checkpoint (format {found!r}, expected {FORMAT!r}); convert "
            "foreign checkpoints with `mpr model convert`"
        )
    if int(doc.get("version", 0)) > VERSION:
        raise TrainingError(
            f"{path}: checkpoint version {doc['version']} is newer than this mpr reads "
            f"({VERSION}); upgrade mpr"
        )
    for key in ("recipe", "model", "epoch"):
        if key not in doc:
            raise TrainingError(f"{path}: checkpoint lacks the '{key}' entry")
    return doc


def capture_rng() -> dict[str, Any]:
    """The global RNG states (python, numpy, torch CPU and CUDA) as weights-only types."""
    version, state, gauss = random.getstate()
    np_state = np.random.get_state(legacy=False)
    state_dict: dict[str, Any] = {
        "python": {"version": version, "state": list(state), "gauss": gauss},
        "numpy": {
            "bit_generator": np_state["bit_generator"],
            "key": torch.from_numpy(np.asarray(np_state["state"]["key"], dtype=np.int64)),
            "pos": int(np_state["state"]["pos"]),
            "has_gauss": int(np_state["has_gauss"]),
            "cached_gaussian": float(np_state["gauss"]),
        },
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available():
        state_dict["cuda"] = torch.cuda.get_rng_state_all()
    return state_dict


def restore_rng(state: Mapping[str, Any]) -> None:
    """Restore what :func:`capture_rng` captured."""
    py = state["python"]
    random.setstate((py["version"], tuple(py["state"]), py["gauss"]))
    npy = state["numpy"]
    np.random.set_state(
        (
            npy["bit_generator"],
            np.asarray(npy["key"], dtype=np.uint32),
            npy["pos"],
            npy["has_gauss"],
            npy["cached_gaussian"],
        )
    )
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(list(state["cuda"]))


def resolve_checkpoint(target: str | Path, output: str | Path | None = None) -> Path:
    """A checkpoint path from a checkpoint file, a run directory or a run id.

    A run id is looked up as ``<output>/*/<run id>/`` (any experiment).
    """
    path = Path(target)
    if path.is_file():
        return path
    candidates: list[Path] = []
    if path.is_dir():
        candidates += [path / CHECKPOINT_DIR / LAST, path / LAST]
    elif output is not None and path.name == str(target):
        candidates += sorted(Path(output).glob(f"*/{target}/{CHECKPOINT_DIR}/{LAST}"))
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    where = f" or a run id under {output}/<experiment>/" if output is not None else ""
    raise TrainingError(
        f"{target}: no checkpoint found; --resume takes a checkpoint file, a run directory "
        f"(holding {CHECKPOINT_DIR}/{LAST}){where}"
    )
