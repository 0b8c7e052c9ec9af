"""Model assembly: sensors -> encoders -> (fuser) -> aggregator per branch -> descriptor.

Nothing here names a sensor or a network: any number of sensors and branches work. A branch
with one input has no fuser; a branch with several needs one (the run spec guarantees it).
"""

from __future__ import annotations

import contextlib
import hashlib
from collections.abc import Iterator, Mapping

import torch
import torch.nn.functional as F
from torch import nn

from .components import Representation
from .refs import DESCRIPTOR_KEY
from .spec import RunSpec


def build_representations(spec: RunSpec) -> dict[str, Representation]:
    """One representation per sensor the branches use, in branch order."""
    reps = spec.registries.representations
    return {name: reps.build(spec.sensors[name].representation.to_mapping())
            for name in spec.used_sensors}


def dummy_inputs(
    spec: RunSpec,
    batch: int = 1,
    representations: Mapping[str, Representation] | None = None,
) -> dict[str, torch.Tensor]:
    """Zero tensors shaped like the rendered inputs of every used sensor."""
    reps = representations or build_representations(spec)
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
        weights: Mapping[str, float] | None = None,
    ) -> None:
        super().__init__()
        self.encoders = nn.ModuleDict(dict(encoders))
        self.fusers = nn.ModuleDict(dict(fusers))
        self.aggregators = nn.ModuleDict(dict(aggregators))
        self.branch_inputs = {b: list(v) for b, v in branch_inputs.items()}
        self.descriptor_parts = list(descriptor)
        #: branch -> factor on its unit descriptor in the final one (missing: 1); the
        #: trainer's model has none (``retrieval_weights``)
        self.descriptor_weights = {b: float(w) for b, w in (weights or {}).items() if w != 1.0}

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
        weights = self.descriptor_weights
        out[DESCRIPTOR_KEY] = torch.cat(
            [out[p] * weights[p] if p in weights else out[p] for p in self.descriptor_parts],
            dim=1,
        )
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


def retrieval_weights(spec: RunSpec) -> dict[str, float]:
    """{branch: ``branches.<name>.weight``} of the branches not weighted 1.

    The weights shape the descriptor that is searched (evaluation, indexes, exports), not
    training: the trainer builds its model without them, so its losses, mining and
    validation see every part at unit length and one training serves any weights.
    """
    return {b: float(branch.weight) for b, branch in spec.branches.items() if branch.weight != 1}


def module_seed(seed: int, name: str) -> int:
    """The seed of module ``name`` (``encoders.radar``, ``aggregators.fusion``, ...) under
    ``init: per_module``: a stable hash of the run's seed and the name."""
    digest = hashlib.sha256(f"{int(seed)}:{name}".encode()).digest()
    return int.from_bytes(digest[:8], "little") & ((1 << 63) - 1)


@contextlib.contextmanager
def module_init(spec: RunSpec, name: str) -> Iterator[None]:
    """Build module ``name`` inside: under ``init: per_module`` its weights come from its own
    generator (the global one is left as it was), so a module starts from the same weights
    in every model of the same seed that has it (a radar branch alone or beside a fusion
    branch); under ``init: global`` nothing changes."""
    if spec.run.init != "per_module":
        yield
        return
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(module_seed(spec.run.seed, name))
        yield


def build_model(spec: RunSpec, weighted: bool = True) -> PlaceRecognitionModel:
    """Assemble the spec's model; feature shapes are found by a zero forward at batch 1.

    The spec was checked (``mpr.validate``): every branch has its inputs, a fuser exactly
    when it has several, and an aggregator. ``weighted=False`` leaves the branch weights out
    of the descriptor (``retrieval_weights``), as training does.
    """
    reg = spec.registries
    reps = build_representations(spec)
    encoders: dict[str, nn.Module] = {}
    feature_shapes: dict[str, tuple[int, ...]] = {}
    for name, rep in reps.items():
        shape = tuple(rep.output_shape)
        config = spec.sensors[name].encoder.to_mapping()
        with module_init(spec, f"encoders.{name}"):
            enc = reg.encoders.build(config, in_channels=shape[0], input_shape=shape)
        encoders[name] = enc
        feature_shapes[name] = _probe_shape(enc, torch.zeros(1, *shape))
    fusers: dict[str, nn.Module] = {}
    aggregators: dict[str, nn.Module] = {}
    for bname, branch in spec.branches.items():
        if branch.fuser is not None:
            shapes = [feature_shapes[s] for s in branch.inputs]
            with module_init(spec, f"fusers.{bname}"):
                fuser = reg.fusers.build(
                    branch.fuser.to_mapping(), in_channels=[s[0] for s in shapes],
                    in_shapes=shapes,
                )
            fusers[bname] = fuser
            agg_in = _probe_shape(fuser, [torch.zeros(1, *s) for s in shapes])
        else:
            agg_in = feature_shapes[branch.inputs[0]]
        with module_init(spec, f"aggregators.{bname}"):
            aggregators[bname] = reg.aggregators.build(
                branch.aggregator.to_mapping(), in_channels=agg_in[0], in_shape=agg_in
            )
    branch_inputs = {b: list(branch.inputs) for b, branch in spec.branches.items()}
    return PlaceRecognitionModel(
        encoders, branch_inputs, fusers, aggregators, list(spec.descriptor_parts),
        retrieval_weights(spec) if weighted else None,
    )
