"""Modules started from another run's weights (``train.init_from``).

``train.init_from: {checkpoint: PATH, modules: [encoders.radar, aggregators.radar]}`` copies
every tensor under those module names from the checkpoint's model into the model about to be
trained, before its first epoch (a resumed run has its own weights already). The names are
the model's module paths (``encoders.<sensor>``, ``fusers.<branch>``, ``aggregators.<branch>``);
each must exist on both sides with the same tensors and shapes. A typical use: LRFusionPR's
radar branch started from a trained radar-only model (docs/training.md).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import torch

from ..errors import RecipeError

KEY = "train.init_from"


def _under(state: Mapping[str, torch.Tensor], module: str) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if k.startswith(module + ".")}


def _modules_of(state: Mapping[str, torch.Tensor]) -> list[str]:
    return sorted({".".join(k.split(".")[:2]) for k in state if k.count(".") >= 2})


def start_modules_from(model: torch.nn.Module, checkpoint: str | Path,
                       modules: Sequence[str]) -> int:
    """Copy the tensors of ``modules`` from ``checkpoint``'s model into ``model``; returns
    how many were copied. Raises a ``RecipeError`` naming the key and what would be valid."""
    from ..checkpoint import load_checkpoint

    if not modules:
        raise RecipeError(f"{KEY}.modules: name the modules to start from {checkpoint} "
                          "(e.g. [encoders.radar, aggregators.radar])")
    path = Path(checkpoint)
    if not path.is_file():
        raise RecipeError(f"{KEY}.checkpoint: no file {path}")
    source = load_checkpoint(path)["model"]  # checked: a mapping of names to tensors
    target = model.state_dict()
    copied: dict[str, torch.Tensor] = {}
    for module in modules:
        theirs, ours = _under(source, module), _under(target, module)
        if not theirs or not ours:
            side, state = (path, source) if not theirs else ("the model", target)
            raise RecipeError(f"{KEY}.modules: no module '{module}' in {side}; its modules: "
                              f"{', '.join(_modules_of(state))}")
        if set(theirs) != set(ours):
            odd = sorted(set(theirs) ^ set(ours))
            raise RecipeError(f"{KEY}.modules: '{module}' differs in {path} and the model "
                              f"(tensors only on one side: {', '.join(odd[:5])})")
        for key, value in theirs.items():
            if value.shape != ours[key].shape:
                raise RecipeError(f"{KEY}.modules: {key} is {tuple(value.shape)} in {path} "
                                  f"but {tuple(ours[key].shape)} in the model")
            copied[key] = value
    model.load_state_dict({**target, **copied})
    return len(copied)
