"""Devices, numeric precision, memory format and seeding for training and evaluation.

A run's ``device`` (``auto`` | ``cpu`` | ``cuda`` | ``cuda:N``) and ``precision`` (``fp32`` |
``bf16`` | ``auto``) (``mpr.spec.RunSettings``) are resolved here. bf16 runs under
``torch.autocast`` on CPU and CUDA (CPUs with AMX run it much faster); descriptors and losses
stay float32. ``auto`` is resolved once per run: for training by :func:`training_precision`
(bf16 where the device runs it fast), for inference by ``mpr.fastpath`` (the same device test
plus a bf16-vs-fp32 check on the first batch).
"""

from __future__ import annotations

import contextlib
import os
import random
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from .errors import RecipeError
from .spec import RUN_PRECISIONS

if TYPE_CHECKING:  # pragma: no cover
    from .fastpath import PrecisionChoice
    from .spec import RunSettings

DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")


def resolve_device(name: str | torch.device | None = "auto") -> torch.device:
    """``auto`` picks CUDA when available, else the CPU; ``cuda`` without a GPU is an error."""
    if isinstance(name, torch.device):
        return name
    name = "auto" if name is None else str(name).strip().lower()
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cpu":
        return torch.device("cpu")
    if name == "cuda" or name.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise RecipeError(
                f"device '{name}': CUDA is not available on this machine; use device: cpu "
                "or device: auto"
            )
        index = name.partition(":")[2]
        if index and (not index.isdigit() or int(index) >= torch.cuda.device_count()):
            raise RecipeError(
                f"device '{name}': no such GPU; this machine has "
                f"{torch.cuda.device_count()} (cuda:0 .. cuda:{torch.cuda.device_count() - 1})"
            )
        return torch.device(name)
    raise RecipeError(f"device '{name}' is not valid; valid: {', '.join(DEVICES)} (or cuda:N)")


def check_precision(precision: str | None) -> str:
    """``fp32`` | ``bf16`` | ``auto``, validated (None means fp32)."""
    value = "fp32" if precision is None else str(precision).strip().lower()
    if value not in RUN_PRECISIONS:
        raise RecipeError(
            f"precision '{precision}' is not valid; valid: {', '.join(RUN_PRECISIONS)}"
        )
    return value


def run_device(run: RunSettings) -> tuple[torch.device, str]:
    """The run's (device, precision as the recipe says it: ``auto`` is not resolved here)."""
    return resolve_device(run.device), check_precision(run.precision)


def training_precision(device: torch.device, precision: str | None) -> PrecisionChoice:
    """The precision a training run on ``device`` uses, and why.

    ``fp32`` and ``bf16`` are kept as asked. ``auto`` becomes bf16 where the device runs it fast
    (``mpr.fastpath.bf16_support``: a GPU with bf16 support, a CPU with AMX-BF16) and fp32
    otherwise; training keeps float32 master weights, so there is no output check as in
    inference. Under torchrun the main process decides for every process.
    """
    from . import distributed
    from .fastpath import PrecisionChoice, bf16_support

    requested = check_precision(precision)
    if requested != "auto":
        return PrecisionChoice(requested, requested, f"{requested} asked for")
    supported, why = bf16_support(device)
    choice = PrecisionChoice("auto", "bf16" if supported else "fp32", why)
    return distributed.broadcast_object(choice, "sharing the precision choice")


def autocast(device: torch.device, precision: str) -> contextlib.AbstractContextManager[Any]:
    """``torch.autocast`` to bf16 for ``precision == "bf16"``, a no-op context for fp32
    (``auto`` must be resolved first)."""
    value = check_precision(precision)
    if value == "auto":
        raise RecipeError("precision 'auto' must be resolved to fp32 or bf16 before it runs")
    if value == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device_type=device.type, dtype=torch.bfloat16)


def use_channels_last(device: torch.device, precision: str = "fp32") -> bool:
    """Whether convolutions get channels-last tensors on this device at this precision.

    On CUDA channels-last feeds tensor cores directly. On the CPU it was measured
    (docs/training.md): in fp32 it did not help, so fp32 CPU runs keep NCHW; under bf16
    autocast it is what makes bf16 fast (oneDNN's AMX kernels), so bf16 CPU runs use it.
    ``MPR_CHANNELS_LAST=0|1`` overrides the choice.
    """
    forced = os.environ.get("MPR_CHANNELS_LAST")
    if forced in ("0", "1"):
        return forced == "1"
    return device.type == "cuda" or (device.type == "cpu" and precision == "bf16")


def to_device(
    inputs: Mapping[str, torch.Tensor | np.ndarray], device: torch.device, channels_last: bool
) -> dict[str, torch.Tensor]:
    """Move a {sensor: B x C x H x W} batch to ``device`` (channels-last when asked)."""
    out: dict[str, torch.Tensor] = {}
    for key, value in inputs.items():
        tensor = torch.as_tensor(value).to(device, non_blocking=True)
        if channels_last and tensor.ndim == 4:
            tensor = tensor.contiguous(memory_format=torch.channels_last)
        out[key] = tensor
    return out


def prepare_model(
    model: torch.nn.Module, device: torch.device, precision: str = "fp32"
) -> torch.nn.Module:
    """Move ``model`` to ``device`` in the memory format :func:`use_channels_last` picks."""
    model.to(device)
    if use_channels_last(device, precision):
        model.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    return model


def seed_everything(seed: int, deterministic: bool = True) -> None:
    """Seed python, numpy and torch; ask torch for deterministic kernels where it has them."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if deterministic:
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
        torch.use_deterministic_algorithms(True, warn_only=True)
        torch.backends.cudnn.benchmark = False
        torch.backends.cudnn.deterministic = True


@contextlib.contextmanager
def eval_mode(model: torch.nn.Module) -> Iterator[torch.nn.Module]:
    """Put ``model`` in eval mode for the block, then restore its previous mode."""
    was_training = model.training
    model.eval()
    try:
        yield model
    finally:
        model.train(was_training)
