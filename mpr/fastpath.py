"""The fast inference path: a precision policy and a model copy prepared for it.

Measured on the paper-size LRFusionPR model on a CPU with AMX-BF16 (``benchmarks/
reference_speed.py``): bf16 pays off there only when three things come together, which is why
``torch.autocast`` alone gained almost nothing:

- **channels-last** tensors: oneDNN's AMX kernels want NHWC; in NCHW every bf16 convolution
  reorders its input and output (in fp32, channels-last alone is slower, so fp32 keeps NCHW);
- **bf16 weights made once**: autocast casts every weight again on every call (the NetVLAD
  projection alone is 10 M values, read in fp32 and written in bf16 per frame at batch 1);
- **batch norms folded into the convolutions** they follow (one pass over each feature map
  fewer);
- **components simplified** where they offer it (``simplify_for_inference()``: the ResNet
  stem of the paper's model sums its weights over the three copies of the one-channel BEV
  that the reference feeds it, instead of copying the input three times).

``torch.compile`` (inductor, weights frozen as constants, so that oneDNN gets them pre-packed
and the ReLUs and residual adds fused into the convolutions) gives about another 1.7x (paper-
size model, batch 1: 28.6 -> 16.8 ms), after a compilation of 10-14 s on an idle 2-core
machine (more on a busy one): it is offered (``compile=True``), not chosen for you.

``precision: auto`` picks bf16 where the CPU has AMX-BF16 or the GPU supports bf16 *and* the
model's bf16 outputs on its first batch match fp32 (cosine >= :data:`COSINE_THRESHOLD` for every
output of every checked frame); fp32 otherwise. The choice and its reason are kept on the
:class:`InferenceModel` and logged.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import os
import signal
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from .devices import RUN_PRECISIONS, check_precision, to_device, use_channels_last

log = logging.getLogger(__name__)

INFERENCE_PRECISIONS: tuple[str, ...] = RUN_PRECISIONS
#: The smallest cosine between a frame's bf16 and fp32 outputs for ``auto`` to keep bf16.
COSINE_THRESHOLD = 0.9999
#: Frames of the first batch that the checks run on (bounds their cost at large batches).
CHECK_FRAMES = 8
#: The smallest cosine for folded batch norms to count as the same model (fp32 rounding only).
FOLD_COSINE = 0.999999

Inputs = Mapping[str, "torch.Tensor | np.ndarray"]


def check_inference_precision(precision: str | None) -> str:
    """``fp32`` | ``bf16`` | ``auto``, validated (None means fp32)."""
    return check_precision(precision)


def cpu_has_amx_bf16() -> bool:
    """Whether this CPU has AMX-BF16 tiles (``amx_bf16`` in /proc/cpuinfo, or torch's check
    where there is no /proc/cpuinfo)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as handle:
            for line in handle:
                if line.startswith("flags"):
                    return "amx_bf16" in line.split()
    except OSError:
        pass
    probe = getattr(torch.cpu, "_is_amx_tile_supported", None)
    return bool(probe()) if callable(probe) else False


def bf16_support(device: torch.device) -> tuple[bool, str]:
    """(whether bf16 is fast on ``device``, the reason in words)."""
    if device.type == "cuda":
        if torch.cuda.is_bf16_supported():
            return True, f"GPU {torch.cuda.get_device_name(device)} supports bf16"
        return False, f"GPU {torch.cuda.get_device_name(device)} has no bf16 support"
    if device.type == "cpu":
        if cpu_has_amx_bf16():
            return True, "CPU has AMX-BF16"
        return False, "CPU has no AMX-BF16 (bf16 would be emulated, slower than fp32)"
    return False, f"bf16 is not supported on device type '{device.type}'"


@dataclass(frozen=True)
class PrecisionChoice:
    """The precision an inference run uses, what was asked for, and why."""

    requested: str  # fp32 | bf16 | auto
    precision: str  # fp32 | bf16
    reason: str
    cosine: float | None = None  # the smallest bf16-vs-fp32 cosine, where it was measured

    def describe(self) -> str:
        return f"{self.precision} ({self.reason})"


# ---- model transforms ----------------------------------------------------------------------


def _parent_and_name(root: nn.Module, path: str) -> tuple[nn.Module, str]:
    parent_path, _, name = path.rpartition(".")
    return (root.get_submodule(parent_path) if parent_path else root), name


def conv_bn_pairs(
    model: nn.Module, sample: Mapping[str, torch.Tensor]
) -> tuple[list[tuple[str, str]], Any]:
    """(convolution, batch norm) module paths where, in a forward on ``sample``, the batch
    norm ran exactly once, on the output of the convolution that ran just before it (once);
    and the outputs of that forward."""
    calls: dict[str, int] = {}
    last: list[Any] = [None, None]  # [module path, output] of the leaf module that ran last
    pairs: list[tuple[str, str]] = []
    hooks = []

    def after(path: str) -> Callable[..., None]:
        def hook(module: nn.Module, args: tuple[Any, ...], output: Any) -> None:
            calls[path] = calls.get(path, 0) + 1
            if isinstance(module, nn.BatchNorm2d) and args and last[1] is args[0]:
                pairs.append((str(last[0]), path))
            last[0], last[1] = path, output

        return hook

    for path, module in model.named_modules():
        if path and not any(True for _ in module.children()):
            hooks.append(module.register_forward_hook(after(path)))
    try:
        with torch.no_grad():
            outputs = model(sample)
    finally:
        for handle in hooks:
            handle.remove()
    modules = dict(model.named_modules())
    foldable = [
        (conv, bn)
        for conv, bn in pairs
        if isinstance(modules[conv], nn.Conv2d)
        and calls[conv] == calls[bn] == 1
        and modules[bn].track_running_stats
        and not modules[bn].training
    ]
    return foldable, outputs


def fold_batch_norms(model: nn.Module, pairs: list[tuple[str, str]]) -> int:
    """Fold each batch norm of ``pairs`` into its convolution (in place, eval mode); the batch
    norm becomes an identity. Returns how many were folded."""
    for conv_path, bn_path in pairs:
        conv, bn = model.get_submodule(conv_path), model.get_submodule(bn_path)
        assert isinstance(conv, nn.Conv2d) and isinstance(bn, nn.BatchNorm2d)
        parent, name = _parent_and_name(model, conv_path)
        setattr(parent, name, fuse_conv_bn_eval(conv, bn))
        parent, name = _parent_and_name(model, bn_path)
        setattr(parent, name, nn.Identity())
    return len(pairs)


def simplify_for_inference(model: nn.Module) -> int:
    """Let every module of ``model`` that offers ``simplify_for_inference()`` rewrite itself
    into an equivalent that computes less (e.g. a ResNet stem fed repeated input channels
    sums its weights instead); returns how many did. Runs on the fast path's copy only."""
    done = 0
    for module in model.modules():
        simplify = getattr(module, "simplify_for_inference", None)
        if callable(simplify) and simplify():
            done += 1
    return done


def cast_weights(model: nn.Module, dtype: torch.dtype = torch.bfloat16) -> int:
    """Cast the weight matrices and kernels (parameters with 2 or more dimensions, except
    embedding tables) to ``dtype`` in place, so that autocast does not cast them on every call.
    Biases, norm parameters and buffers stay float32. Returns how many were cast."""
    cast = 0
    for module in model.modules():
        if isinstance(module, nn.Embedding):
            continue
        for param in module.parameters(recurse=False):
            if param.ndim >= 2 and param.is_floating_point():
                param.data = param.data.to(dtype)
                cast += 1
    return cast


def output_cosine(a: Mapping[str, torch.Tensor], b: Mapping[str, torch.Tensor]) -> float:
    """The smallest cosine, over every output and frame, between two models' outputs."""
    worst = 1.0
    for key, value in a.items():
        x = value.detach().float().flatten(1)
        y = b[key].detach().float().flatten(1)
        cos = F.cosine_similarity(x, y, dim=1, eps=1e-12)
        both_zero = (x.norm(dim=1) == 0) & (y.norm(dim=1) == 0)
        cos = torch.where(both_zero, torch.ones_like(cos), cos)
        worst = min(worst, float(cos.min())) if cos.numel() else worst
    return worst


def _frames(batch: Mapping[str, torch.Tensor], n: int) -> dict[str, torch.Tensor]:
    return {k: v[:n] for k, v in batch.items()}


def _pad(
    batch: Mapping[str, torch.Tensor], size: int, channels_last: bool
) -> dict[str, torch.Tensor]:
    """Repeat the last frame so that the batch has ``size`` frames."""
    out = {}
    for key, value in batch.items():
        extra = value[-1:].expand(size - value.shape[0], *value.shape[1:])
        padded = torch.cat([value, extra])
        if channels_last and padded.ndim == 4:
            padded = padded.contiguous(memory_format=torch.channels_last)
        out[key] = padded
    return out


# ---- the prepared model --------------------------------------------------------------------


class InferenceModel:
    """A model ready for descriptor inference at a precision (see the module docstring).

    Call it with a {sensor: B x C x H x W} batch (numpy or torch, any device): it returns the
    model's outputs as float32 tensors on ``device``. The first call prepares the run: for bf16
    an eval-mode copy of the model with folded batch norms (kept only if its fp32 outputs
    match the original's), bf16 weights and channels-last tensors; for ``auto`` the precision
    check on the first batch (up to :data:`CHECK_FRAMES` frames). The copy is a snapshot: make
    a new ``InferenceModel`` after the weights change. The fp32 path runs ``model`` itself.
    """

    def __init__(
        self,
        model: nn.Module,
        device: torch.device,
        precision: str = "auto",
        compile: bool = False,
        threshold: float = COSINE_THRESHOLD,
    ) -> None:
        self.original = model
        self.device = device
        self.requested = check_inference_precision(precision)
        self.compile = compile
        self.threshold = threshold
        self.choice: PrecisionChoice | None = None
        self.module: nn.Module = model  # what runs (a prepared copy for bf16)
        self.channels_last = use_channels_last(device)
        self.folded = 0
        self._bf16 = False  # run under bf16 autocast
        self._runner: Callable[[dict[str, torch.Tensor]], Any] | None = None
        self._compiled_batch = 0
        self.compile_note = ""
        if self.requested != "fp32":
            supported, why = bf16_support(device)
            if self.requested == "auto" and not supported:
                self.choice = PrecisionChoice("auto", "fp32", why)
            elif self.requested == "bf16" and not supported:
                log.warning("precision bf16 asked for, but %s", why)

    @property
    def precision(self) -> str:
        """The precision in use (``auto`` is resolved by the first batch)."""
        return self.choice.precision if self.choice is not None else self.requested

    def autocast(self) -> contextlib.AbstractContextManager[Any]:
        """bf16 autocast on the device for the bf16 path, a no-op context for fp32."""
        if not self._bf16:
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)

    def inputs(self, batch: Inputs) -> dict[str, torch.Tensor]:
        """The batch on the device, in the memory format the prepared model wants."""
        return to_device(batch, self.device, self.channels_last)

    def __call__(self, batch: Inputs) -> dict[str, torch.Tensor]:
        if self._runner is None:
            self.prepare(batch)
        inputs = self.inputs(batch)
        assert self._runner is not None
        size = next(iter(inputs.values())).shape[0] if inputs else 0
        if self._compiled_batch and 0 < size < self._compiled_batch:
            padded = self._run(_pad(inputs, self._compiled_batch, self.channels_last))
            return {k: v[:size] for k, v in padded.items()}
        return self._run(inputs)

    def _run(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        assert self._runner is not None
        with torch.no_grad(), self.autocast():
            outputs = self._runner(inputs)
        return {k: v.float() for k, v in outputs.items()}

    def prepare(self, batch: Inputs) -> PrecisionChoice:
        """Prepare the run on ``batch`` (the first batch), once; returns the precision choice."""
        if self._runner is not None:
            assert self.choice is not None
            return self.choice
        if self.precision == "fp32":
            self.choice = self.choice or PrecisionChoice(self.requested, "fp32", "fp32 asked for")
            self.module = self.original
            self.channels_last = use_channels_last(self.device)
        else:
            self._prepare_bf16(batch)
        assert self.choice is not None
        self._runner = self.module
        if self.compile:
            self._compile(batch)
        log.info("inference precision: %s", self.choice.describe())
        return self.choice

    def _prepare_bf16(self, batch: Inputs) -> None:
        forced = os.environ.get("MPR_CHANNELS_LAST")
        self.channels_last = forced == "1" if forced in ("0", "1") else True
        sample = _frames(to_device(batch, self.device, False), CHECK_FRAMES)
        with torch.no_grad():
            prepared = copy.deepcopy(self.original).eval()
            pairs, want = conv_bn_pairs(prepared, sample)  # want: the fp32 outputs
            if simplify_for_inference(prepared):  # in place: ``prepared`` is a copy
                simple_pairs, got = conv_bn_pairs(prepared, sample)
                if output_cosine(want, got) >= FOLD_COSINE:
                    pairs = simple_pairs
                else:  # not the same model after all: start again from the original
                    prepared = copy.deepcopy(self.original).eval()
            if pairs:
                folded = copy.deepcopy(prepared)
                fold_batch_norms(folded, pairs)
                if output_cosine(want, folded(sample)) >= FOLD_COSINE:
                    prepared, self.folded = folded, len(pairs)
            if self.channels_last:
                prepared = prepared.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            cast_weights(prepared)
        self.module, self._bf16 = prepared, True
        if self.requested == "bf16":
            self.choice = PrecisionChoice("bf16", "bf16", "bf16 asked for")
            return
        self._runner = prepared
        try:
            got = self._run(self.inputs(_frames(batch, CHECK_FRAMES)))
        except RuntimeError as exc:  # an operation without a bf16 kernel
            self._runner = None
            self._fall_back(f"the model fails in bf16 ({exc.__class__.__name__}: {exc})")
            return
        self._runner = None
        cosine = output_cosine(want, got)
        _, why = bf16_support(self.device)
        if cosine >= self.threshold:
            self.choice = PrecisionChoice(
                "auto",
                "bf16",
                f"{why}; bf16 outputs match fp32 on the first batch (cosine {cosine:.6f} >= "
                f"{self.threshold})",
                cosine,
            )
        else:
            self._fall_back(
                f"{why}, but bf16 outputs differ from fp32 on the first batch (cosine "
                f"{cosine:.6f} < {self.threshold})",
                cosine,
            )

    def _fall_back(self, reason: str, cosine: float | None = None) -> None:
        self.choice = PrecisionChoice(self.requested, "fp32", reason, cosine)
        self.module, self._bf16 = self.original, False
        self.folded = 0
        self.channels_last = use_channels_last(self.device)

    def _compile(self, batch: Inputs) -> None:
        """Replace the runner by ``torch.compile`` of the module (weights frozen); on any
        compiler failure keep the eager module and say why in ``compile_note``."""
        module = self.module if self.module is not self.original else copy.deepcopy(self.module)
        compiled = _frozen(torch.compile(module.eval(), dynamic=False))
        inputs = self.inputs(batch)
        eager, self._runner = self._runner, compiled
        try:
            self._run(inputs)
        except Exception as exc:  # noqa: BLE001 - compilers fail in many ways; eager still works
            self._runner = eager
            self.compile_note = f"torch.compile failed, eager used ({type(exc).__name__}: {exc})"
            log.warning(self.compile_note)
            return
        self._compiled_batch = next(iter(inputs.values())).shape[0] if inputs else 0
        self.compile_note = "torch.compile (inductor, frozen weights)"


def _frozen(compiled: Callable[..., Any]) -> Callable[..., Any]:
    """``compiled`` called with inductor's weight freezing on, so that every compilation it
    makes (the first call, a new batch size) treats the weights as constants: that is what
    lets inductor pre-pack them for oneDNN and fuse ReLUs and residual adds into the
    convolutions. ``torch.compile(options={"freezing": True})`` did not reach that pass.

    Ctrl-C (or SIGTERM) during a call is held until the call returns and raised then: landing
    inside the compiler, it could be swallowed (a weakref callback prints "Exception ignored"
    and the compilation goes on as if nothing happened). A second one raises at once."""
    from torch._inductor import config

    from .signals import StopRequests, Terminated

    def run(*args: Any, **kwargs: Any) -> Any:
        with StopRequests() as stop, config.patch(freezing=True):
            out = compiled(*args, **kwargs)
        if stop.signum == signal.SIGTERM:
            raise Terminated(f"received signal {stop.signum}")
        if stop.requested:
            raise KeyboardInterrupt(f"received signal {stop.signum}")
        return out

    return run


def prepare_for_inference(
    model: nn.Module,
    device: torch.device,
    precision: str = "auto",
    sample: Inputs | None = None,
    compile: bool = False,
) -> InferenceModel:
    """An :class:`InferenceModel` for ``model`` on ``device`` at ``precision`` (``fp32`` |
    ``bf16`` | ``auto``); with ``sample`` (a batch) it is prepared, and ``auto`` decided, now
    instead of on the first call."""
    runner = InferenceModel(model, device, precision, compile=compile)
    if sample is not None:
        runner.prepare(sample)
    return runner


def decide_auto_precision(
    model: nn.Module, device: torch.device, sample: Inputs
) -> PrecisionChoice:
    """``precision: auto`` decided once on ``sample`` (a batch of up to ``CHECK_FRAMES``
    frames), so that a whole evaluation or index is computed at one precision."""
    from .devices import eval_mode

    with eval_mode(model):
        runner = prepare_for_inference(model, device, "auto", sample=sample)
    assert runner.choice is not None
    return runner.choice
