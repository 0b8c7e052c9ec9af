"""Model assembly: sensors -> encoders -> (fuser) -> aggregator per branch -> descriptor.

Nothing here names a sensor or a network: any number of sensors and branches work. A branch
with one input has no fuser; a branch with several needs one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from .components import Representation
from .errors import RecipeError
from .registry import Registries

DESCRIPTOR_KEY = "descriptor"


def _registries(registries: Registries | None) -> Registries:
    if registries is not None:
        return registries
    from .plugins import get_registries

    return get_registries()


def _section(recipe: Mapping[str, Any], key: str, kind: type) -> Any:
    value = recipe.get(key)
    if not isinstance(value, kind):
        raise RecipeError(
            f"recipe key '{key}' must be a {kind.__name__}; got {type(value).__name__} "
            f"(run `mpr recipe check` for the full list of problems)"
        )
    return value


def _used_sensors(recipe: Mapping[str, Any]) -> list[str]:
    sensors = _section(recipe, "sensors", dict)
    branches = _section(recipe, "branches", dict)
    used: list[str] = []
    for bname, branch in branches.items():
        for s in branch.get("inputs", []):
            if s not in sensors:
                raise RecipeError(f"branches.{bname}.inputs: sensor '{s}' is not declared")
            if s not in used:
                used.append(s)
    return used


def build_representations(
    recipe: Mapping[str, Any], registries: Registries | None = None
) -> dict[str, Representation]:
    """One representation per sensor the branches use, in recipe order."""
    reg = _registries(registries)
    sensors = _section(recipe, "sensors", dict)
    return {
        name: reg.representations.build(sensors[name]["representation"])
        for name in _used_sensors(recipe)
    }


def dummy_inputs(
    recipe: Mapping[str, Any],
    batch: int = 1,
    registries: Registries | None = None,
    representations: Mapping[str, Representation] | None = None,
) -> dict[str, torch.Tensor]:
    """Zero tensors shaped like the rendered inputs of every used sensor."""
    reps = representations or build_representations(recipe, registries)
    return {s: torch.zeros(batch, *rep.output_shape) for s, rep in reps.items()}


class PlaceRecognitionModel(nn.Module):
    """Encoders per sensor, a fuser per multi-input branch, an aggregator per branch."""

    def __init__(
        self,
        encoders: Mapping[str, nn.Module],
        branch_inputs: Mapping[str, list[str]],
        fusers: Mapping[str, nn.Module],
        aggregators: Mapping[str, nn.Module],
        descriptor: list[str],
    ) -> None:
        super().__init__()
        self.encoders = nn.ModuleDict(dict(encoders))
        self.fusers = nn.ModuleDict(dict(fusers))
        self.aggregators = nn.ModuleDict(dict(aggregators))
        self.branch_inputs = {b: list(v) for b, v in branch_inputs.items()}
        self.descriptor_parts = list(descriptor)

    @property
    def sensors(self) -> list[str]:
        return list(self.encoders.keys())

    def features(self, inputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        missing = [s for s in self.encoders if s not in inputs]
        if missing:
            raise KeyError(f"model inputs lack sensor(s) {missing}; got {sorted(inputs)}")
        return {s: enc(inputs[s]) for s, enc in self.encoders.items()}

    def branch(self, name: str, features: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """One branch's L2-normalised descriptor from the encoded features."""
        feats = [features[s] for s in self.branch_inputs[name]]
        x = self.fusers[name](feats) if name in self.fusers else feats[0]
        return F.normalize(self.aggregators[name](x), p=2, dim=1)

    def forward(self, inputs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        features = self.features(inputs)
        out = {b: self.branch(b, features) for b in self.branch_inputs}
        out[DESCRIPTOR_KEY] = torch.cat([out[p] for p in self.descriptor_parts], dim=1)
        return out


@torch.no_grad()
def _probe_shape(module: nn.Module, x: torch.Tensor | list[torch.Tensor]) -> tuple[int, ...]:
    was_training = module.training
    module.eval()
    try:
        y = module(x)
    finally:
        module.train(was_training)
    return tuple(y.shape[1:])


def build_model(
    recipe: Mapping[str, Any], registries: Registries | None = None
) -> PlaceRecognitionModel:
    """Assemble the recipe's model; feature shapes are found by a zero forward at batch 1."""
    reg = _registries(registries)
    sensors = _section(recipe, "sensors", dict)
    branches = _section(recipe, "branches", dict)
    descriptor = recipe.get("descriptor") or list(branches)
    if isinstance(descriptor, str):
        descriptor = [descriptor]
    for part in descriptor:
        if part not in branches:
            raise RecipeError(
                f"descriptor part '{part}' is not a branch; branches: {list(branches)}"
            )
    reps = build_representations(recipe, reg)
    encoders: dict[str, nn.Module] = {}
    feature_shapes: dict[str, tuple[int, ...]] = {}
    for name, rep in reps.items():
        shape = tuple(rep.output_shape)
        enc = reg.encoders.build(sensors[name]["encoder"], in_channels=shape[0], input_shape=shape)
        encoders[name] = enc
        feature_shapes[name] = _probe_shape(enc, torch.zeros(1, *shape))
    fusers: dict[str, nn.Module] = {}
    aggregators: dict[str, nn.Module] = {}
    branch_inputs: dict[str, list[str]] = {}
    for bname, branch in branches.items():
        inputs = list(branch.get("inputs") or [])
        if not inputs:
            raise RecipeError(f"branches.{bname}.inputs: a branch needs at least one sensor")
        branch_inputs[bname] = inputs
        fuser_cfg = branch.get("fuser")
        if len(inputs) > 1 and not fuser_cfg:
            raise RecipeError(f"branches.{bname}: {len(inputs)} inputs need a 'fuser'")
        if len(inputs) == 1 and fuser_cfg:
            raise RecipeError(f"branches.{bname}: a branch with one input has no 'fuser'")
        if fuser_cfg:
            shapes = [feature_shapes[s] for s in inputs]
            fuser = reg.fusers.build(
                fuser_cfg, in_channels=[s[0] for s in shapes], in_shapes=shapes
            )
            fusers[bname] = fuser
            zeros = [torch.zeros(1, *s) for s in shapes]
            agg_in = _probe_shape(fuser, zeros)
        else:
            agg_in = feature_shapes[inputs[0]]
        if "aggregator" not in branch:
            raise RecipeError(f"branches.{bname}: missing 'aggregator'")
        aggregators[bname] = reg.aggregators.build(
            branch["aggregator"], in_channels=agg_in[0], in_shape=agg_in
        )
    return PlaceRecognitionModel(encoders, branch_inputs, fusers, aggregators, list(descriptor))
