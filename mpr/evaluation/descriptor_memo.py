"""Descriptors kept in memory across evaluations of one network (a study's rows that share a
training and differ only in retrieval settings).

Inside :func:`remembered_descriptors`, ``evaluate`` keeps every descriptor array it computes,
keyed on the network (:func:`network_of`: its state-dict tensors, module tree and descriptor
layout, not its retrieval weights), the image source (:func:`source_key`), the frame ids, the
precision, the batch size and the device. At fp32 what is kept is the unweighted parts of the
descriptor; the retrieval weights (``branches.<name>.weight``) are applied to them afterwards,
one float32 multiplication per element as ``PlaceRecognitionModel.forward`` does, so a
weighted row gets the very descriptors the model would compute. Outside the block nothing is
kept.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..refs import DESCRIPTOR_KEY
from ..views import ArrayMemo, View, ViewImages, active_memo_block, shared_memo_block

if TYPE_CHECKING:  # pragma: no cover
    from ..components import ProgressCallback
    from ..spec import RunSpec

Gather = Callable[[Callable[[list[str]], np.ndarray]], np.ndarray]
"""Given ``compute(ids)``, all rows (``mpr.distributed.gather_rows`` under torchrun)."""

DEFAULT_BYTES = 1 << 30


class DescriptorMemo(ArrayMemo):
    """A bounded memo of computed descriptors: {output key: N x D float32} by memo key."""


_ACTIVE: list[DescriptorMemo] = []


@contextlib.contextmanager
def remembered_descriptors(max_bytes: int = DEFAULT_BYTES) -> Iterator[DescriptorMemo]:
    """Within the block, evaluations reuse the descriptors computed before (up to
    ``max_bytes``, the least recently used dropped first)."""
    with active_memo_block(_ACTIVE, DescriptorMemo(max_bytes)) as memo:
        yield memo


@contextlib.contextmanager
def shared_descriptors(max_bytes: int = DEFAULT_BYTES) -> Iterator[DescriptorMemo]:
    """:func:`remembered_descriptors` unless a memo is active already, which the block then
    uses (a study worker keeps one memo over all the parts it runs)."""
    with shared_memo_block(_ACTIVE, lambda: DescriptorMemo(max_bytes)) as memo:
        yield memo


def active_memo() -> DescriptorMemo | None:
    """The memo of the innermost :func:`remembered_descriptors` block, if any."""
    return _ACTIVE[-1] if _ACTIVE else None


@dataclass(frozen=True)
class Network:
    """What a model's descriptors depend on (:func:`network_of`)."""

    digest: str  # state-dict tensors, module tree, branch inputs and descriptor parts
    parts: tuple[str, ...]  # the descriptor's parts in order; () unless weighable afterwards
    weights: tuple[tuple[str, float], ...]  # the retrieval weights other than 1

    def reweighable(self, precision: str) -> bool:
        """Are the weights applied exactly after the fact? At fp32: the model multiplies
        float32 parts by each weight as float32, as :func:`combined` does."""
        return bool(self.parts) and precision == "fp32"


def _model_config(spec: RunSpec) -> dict[str, Any]:
    """The spec's settings that build the model, the branch weights left out."""
    sensors = {s: {"representation": spec.sensors[s].representation.to_mapping(),
                   "encoder": spec.sensors[s].encoder.to_mapping()}
               for s in spec.used_sensors}
    branches = {b: {"inputs": list(branch.inputs),
                    "fuser": branch.fuser.to_mapping() if branch.fuser is not None else None,
                    "aggregator": branch.aggregator.to_mapping()}
                for b, branch in spec.branches.items()}
    return {"sensors": sensors, "branches": branches, "descriptor": list(spec.descriptor_parts)}


def network_of(model: Any, spec: RunSpec | None = None) -> Network:
    """The :class:`Network` of ``model`` (its weights hashed once; ``spec``'s model settings
    too when given): models that compute different descriptors never share a digest."""
    import torch

    from ..model import PlaceRecognitionModel

    digest = hashlib.sha256()

    def feed(text: str) -> None:
        digest.update(text.encode())
        digest.update(b"\0")

    # the parts are weighted after the fact only where the descriptor is made as ours makes it
    ours = getattr(type(model), "forward", None) is PlaceRecognitionModel.forward
    parts = tuple(str(p) for p in model.descriptor_parts) if ours else ()
    feed(f"{type(model).__module__}.{type(model).__qualname__}")
    feed(repr(model))
    feed(json.dumps({"parts": getattr(model, "descriptor_parts", None),
                     "inputs": getattr(model, "branch_inputs", None)}, sort_keys=True, default=str))
    if spec is not None:
        feed(json.dumps(_model_config(spec), sort_keys=True, default=str))
    for name, value in model.state_dict().items():
        if isinstance(value, torch.Tensor):
            tensor = value.detach().cpu().contiguous()
            feed(f"{name}|{tensor.dtype}|{tuple(tensor.shape)}")
            digest.update(tensor.reshape(-1).view(torch.uint8).numpy())
        else:
            feed(f"{name}|{value!r}")
    weights = getattr(model, "descriptor_weights", None) or {}
    return Network(digest.hexdigest(), parts,
                   tuple(sorted((str(b), float(w)) for b, w in weights.items())))


def source_key(source: Any) -> tuple | None:
    """What the images of an image source depend on besides the frame ids: a pipeline's (or a
    :class:`ViewImages`' pipeline's) prepared entry of every sensor (dataset and
    representation settings), and the view: its ``memo_key`` (and seed, with augmentations),
    or else its angle and offset. None when the source has no such identity (a view with
    unnamed augmentations, a source without prepared entries): its descriptors are not kept.
    """
    if isinstance(source, ViewImages):
        pipeline, view, seed, named = source.pipeline, source.view, source.seed, source.memo_key
    else:
        pipeline, view, seed, named = source, View(), 0, None
    entry_path = getattr(pipeline, "entry_path", None)
    renderer = getattr(pipeline, "renderer", None)
    if entry_path is None or renderer is None:
        return None
    if named is not None:  # the seed drives the augmentations only
        how: tuple = ("named", str(named), int(seed) if view.augmentations else None)
    elif view.augmentations:
        return None
    else:
        how = ("view", float(view.angle), float(view.dx), float(view.dy))
    sensors = tuple((s, str(entry_path(s))) for s in sorted(renderer.representations))
    return how, sensors, bool(getattr(pipeline, "use_cache", True))


def _ids_key(ids: Sequence[str]) -> tuple[int, str]:
    text = json.dumps([str(i) for i in ids])
    return len(ids), hashlib.sha256(text.encode()).hexdigest()


def combined(parts: dict[str, np.ndarray], network: Network, precision: str) -> np.ndarray:
    """The final descriptor from what the memo keeps (a new array): the parts times their
    weights, concatenated, or the kept descriptor itself."""
    if not network.reweighable(precision):
        return parts[DESCRIPTOR_KEY].copy()
    weights = dict(network.weights)
    return np.concatenate(
        [parts[p] * np.float32(weights[p]) if p in weights else parts[p] for p in network.parts],
        axis=1,
    )


def memo_descriptors(
    network: Network,
    model: Any,
    source: Any,
    ids: Sequence[str],
    batch_size: int,
    device: Any,
    precision: str,
    gather: Gather,
    progress: Callable[[], ProgressCallback | None],
) -> np.ndarray | None:
    """The final descriptors of ``ids`` from the active memo, computed (through ``gather``) and
    kept on a miss; None without an active memo or a :func:`source_key`, when the caller
    computes them itself. ``progress`` makes the bar of a computation (a hit shows it done).
    """
    from ..inference import compute_branch_descriptors

    memo = active_memo()
    view = source_key(source)
    if memo is None or view is None:
        return None
    exact = network.reweighable(precision)
    key = (network.digest, () if exact else network.weights, view, _ids_key(ids), precision,
           int(batch_size), str(device))
    found = memo.get(key)
    if found is not None:
        bar = progress()
        if bar is not None:
            bar(len(ids), len(ids))
        return combined(found, network, precision)
    keys = list(dict.fromkeys(network.parts)) if exact else [DESCRIPTOR_KEY]
    shard: dict[str, np.ndarray] = {}

    def one(output: str) -> Callable[[list[str]], np.ndarray]:
        def compute(some: list[str]) -> np.ndarray:
            if not shard:  # this process's rows, every output at once
                shard.update(compute_branch_descriptors(
                    model, source, some, batch_size, device, precision, progress(), keys=keys))
            return shard[output]

        return compute

    found = {k: gather(one(k)) for k in keys}
    memo.put(key, found)
    return combined(found, network, precision)
