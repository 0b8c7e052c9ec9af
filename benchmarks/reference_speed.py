"""mpr's paper-size LRFusionPR against the reference implementation, in one process.

Usage::

    .venv/bin/python benchmarks/reference_speed.py [--threads 2] [--batches 1,32]
        [--iters 20] [--batch-iters 3] [--compile] [--train-iters 2] [--tuples 8]
        [--skip-train]

The paper's training step (8 tuples, 96 frames) needs on the order of 20 GB in fp32 (one
12-frame tuple peaked at 3.6 GB for the whole script); ``--tuples 2`` fits a smaller machine,
and the ratios compare frames per second.

The reference is the independent re-implementation of the reference repository's forward in
``tests/test_convert.py`` (its module and parameter names; the released code is not a package
this benchmark can import). It gets random weights and batch-norm statistics; mpr's model gets
the same weights through ``mpr convert lrfusionpr``, and both see the same random inputs (the
reference its 3-channel copies, made outside the timed region), so the descriptors agree
(checked, fp32). The cases of a table run in turn, iteration after iteration, so that load from
other processes hits them alike; every figure is a median, and ratios are to the reference's
fp32 time in the same table.

Inference (eval mode, no grad), per batch size:

- reference fp32, and the reference under bf16 autocast with the model in channels-last (the
  fastest way to run the reference code unchanged);
- mpr fp32 (``precision: fp32``) and mpr ``precision: auto`` (``mpr.fastpath``: bf16 with
  folded batch norms, bf16 weights and channels-last where the CPU has AMX-BF16);
- with ``--compile``: mpr ``auto`` compiled by ``torch.compile`` (inductor, frozen weights);
  the compile time is printed.

Training step (``--tuples`` tuples of 1 query + 1 positive + 10 negatives, the paper's 8 x 12
frames): forward, the recipe's losses (lazy triplet + structure-aware distillation, mpr's
implementation for both models), backward and an Adam step; for the reference, mpr fp32 (what
``mpr train`` runs at ``precision: fp32``), mpr under bf16 autocast (``precision: bf16``) and
mpr under bf16 autocast in channels-last. Reported as throughput ratios (frames/s over the
reference's).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from torch import nn

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from mpr_lrfusionpr.converter import LRFusionPRConverter  # noqa: E402
from test_convert import Reference, save_reference  # noqa: E402

from mpr.fastpath import output_cosine, prepare_for_inference  # noqa: E402
from mpr.model import build_model  # noqa: E402
from mpr.plugins import get_registries  # noqa: E402
from mpr.training.losses import build_losses, total_loss  # noqa: E402
from mpr.validate import build_spec  # noqa: E402

CL = torch.channels_last
LIDAR, RADAR = (1, 200, 900), (1, 50, 225)


def randomised_reference(seed: int = 0) -> Reference:
    """The reference with random weights, batch-norm statistics and biases (eval mode)."""
    torch.manual_seed(seed)
    ref = Reference()
    with torch.no_grad():
        for m in ref.modules():
            if isinstance(m, (nn.BatchNorm2d, nn.BatchNorm1d, nn.LayerNorm)):
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.2, 0.2)
            if isinstance(m, (nn.BatchNorm2d, nn.BatchNorm1d)):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 1.5)
            if isinstance(m, nn.MultiheadAttention):
                m.in_proj_bias.uniform_(-0.2, 0.2)
                m.out_proj.bias.uniform_(-0.2, 0.2)
    return ref.eval()


def converted(ref: Reference) -> tuple[nn.Module, Any]:
    """mpr's model with the reference's weights (through the converter), and its spec."""
    with tempfile.TemporaryDirectory() as tmp:
        src = save_reference(Path(tmp) / "ref.pth.tar", ref.state_dict())
        out = LRFusionPRConverter().convert(src, Path(tmp) / "mpr.pt")
        doc = torch.load(out, weights_only=True)
    spec = build_spec(doc["recipe"], get_registries())
    model = build_model(spec)
    model.load_state_dict(doc["model"], strict=True)
    return model.eval(), spec


def random_frames(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` random LiDAR and radar BEVs of the paper's sizes."""
    gen = torch.Generator().manual_seed(seed)
    return torch.rand(n, *LIDAR, generator=gen), torch.rand(n, *RADAR, generator=gen)


def reference_outputs(out: tuple[torch.Tensor, ...]) -> dict[str, torch.Tensor]:
    d, d_r, concat = out
    return {"fusion": d, "radar": d_r, "descriptor": concat}


def alternate(
    cases: dict[str, Callable[[], Any]], warmup: int, iters: int
) -> dict[str, list[float]]:
    """Seconds per call of each case, the cases taking turns."""
    for fn in cases.values():
        for _ in range(warmup):
            fn()
    seconds: dict[str, list[float]] = {name: [] for name in cases}
    for _ in range(iters):
        for name, fn in cases.items():
            start = time.perf_counter()
            fn()
            seconds[name].append(time.perf_counter() - start)
    return seconds


def report(title: str, seconds: dict[str, list[float]], frames: int, base: str) -> None:
    base_ms = statistics.median(seconds[base]) * 1e3
    print(f"\n{title}")
    print(f"  {'case':<48} {'median ms':>10} {'p90 ms':>9} {'frames/s':>9} {'x ref time':>10}")
    for name, values in seconds.items():
        ms = sorted(v * 1e3 for v in values)
        median = statistics.median(ms)
        p90 = ms[min(len(ms) - 1, round(0.9 * (len(ms) - 1)))]
        print(f"  {name:<48} {median:10.1f} {p90:9.1f} {frames / median * 1e3:9.2f} "
              f"{median / base_ms:10.3f}")


def bench_inference(ref: Reference, model: nn.Module, batch: int, iters: int,
                    compile_model: bool) -> None:
    lidar, radar = random_frames(batch, seed=batch)
    inputs = {"lidar": lidar, "radar": radar}
    l3, r3 = lidar.repeat(1, 3, 1, 1), radar.repeat(1, 3, 1, 1)
    ref_cl = copy.deepcopy(ref).to(memory_format=CL)  # type: ignore[call-overload]
    l3_cl, r3_cl = l3.contiguous(memory_format=CL), r3.contiguous(memory_format=CL)
    cpu = torch.device("cpu")
    with torch.no_grad():
        want = reference_outputs(ref(l3, r3))
        agree = output_cosine(want, model(inputs))
    fast = prepare_for_inference(model, cpu, "auto", sample=inputs)
    assert fast.choice is not None
    print(f"\nbatch {batch}: mpr fp32 vs reference cosine {agree:.7f}; auto -> "
          f"{fast.choice.describe()}; fast path vs reference fp32 cosine "
          f"{output_cosine(want, fast(inputs)):.6f}")

    def bf16() -> contextlib.AbstractContextManager[Any]:
        return torch.autocast("cpu", dtype=torch.bfloat16)

    def ref_bf16_cl() -> Any:
        with bf16():
            return ref_cl(l3_cl, r3_cl)

    cases: dict[str, Callable[[], Any]] = {
        "reference fp32": lambda: ref(l3, r3),
        "reference bf16 autocast + channels-last": ref_bf16_cl,
        "mpr fp32": lambda: model(inputs),
        f"mpr auto ({fast.precision}, fast path)": lambda: fast(inputs),
    }
    if compile_model:
        start = time.perf_counter()
        compiled = prepare_for_inference(model, cpu, "auto", sample=inputs, compile=True)
        print(f"  torch.compile: {time.perf_counter() - start:.1f} s ({compiled.compile_note}); "
              f"vs reference fp32 cosine {output_cosine(want, compiled(inputs)):.6f}")
        cases[f"mpr auto ({compiled.precision}) + torch.compile"] = lambda: compiled(inputs)
    with torch.no_grad():
        seconds = alternate(cases, warmup=1 if batch > 4 else 3, iters=iters)
    report(f"inference, batch {batch}, {torch.get_num_threads()} thread(s)", seconds, batch,
           "reference fp32")


def bench_training(ref: Reference, model: nn.Module, spec: Any, tuples: int, negatives: int,
                   iters: int) -> None:
    per = 2 + negatives
    frames = tuples * per
    lidar, radar = random_frames(frames, seed=7)
    inputs = {"lidar": lidar, "radar": radar}
    inputs_cl = {k: v.contiguous(memory_format=CL) for k, v in inputs.items()}
    l3, r3 = lidar.repeat(1, 3, 1, 1), radar.repeat(1, 3, 1, 1)
    terms = build_losses(spec)
    ref_t = copy.deepcopy(ref).train()
    mpr_t = copy.deepcopy(model).train()
    mpr_cl = copy.deepcopy(model).train().to(memory_format=CL)  # type: ignore[call-overload]
    optimizers = {id(m): torch.optim.Adam(m.parameters(), lr=5e-5) for m in (ref_t, mpr_t, mpr_cl)}

    def step(module: nn.Module, run: Callable[[], dict[str, torch.Tensor]],
             autocast: bool) -> Callable[[], float]:
        def go() -> float:
            opt = optimizers[id(module)]
            opt.zero_grad(set_to_none=True)
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
                outputs = run()
            descriptors = {k: v.float().reshape(tuples, per, -1) for k, v in outputs.items()}
            loss, _ = total_loss(terms, descriptors, 1, "benchmark")
            loss.backward()
            opt.step()
            return float(loss.detach())

        return go

    cases = {
        "reference fp32": step(ref_t, lambda: reference_outputs(ref_t(l3, r3)), False),
        "mpr fp32 (precision: fp32)": step(mpr_t, lambda: mpr_t(inputs), False),
        "mpr bf16 autocast (precision: bf16)": step(mpr_t, lambda: mpr_t(inputs), True),
        "mpr bf16 autocast + channels-last": step(mpr_cl, lambda: mpr_cl(inputs_cl), True),
    }
    seconds = alternate(cases, warmup=1, iters=iters)
    report(f"training step, {tuples} tuples x (1 + 1 + {negatives}) = {frames} frames, "
           f"{torch.get_num_threads()} thread(s)", seconds, frames, "reference fp32")
    base = statistics.median(seconds["reference fp32"])
    for name, values in seconds.items():
        if name != "reference fp32":
            print(f"  {name}: {base / statistics.median(values):.2f}x the reference's frames/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--batches", default="1,32", help="inference batch sizes")
    parser.add_argument("--iters", type=int, default=20, help="timed runs at batch 1")
    parser.add_argument("--batch-iters", type=int, default=3, help="timed runs at batch > 4")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile")
    parser.add_argument("--train-iters", type=int, default=2, help="timed training steps")
    parser.add_argument("--tuples", type=int, default=8, help="tuples per training step")
    parser.add_argument("--negatives", type=int, default=10, help="negatives per tuple")
    parser.add_argument("--skip-train", action="store_true", help="inference only")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    ref = randomised_reference()
    model, spec = converted(ref)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), "
          f"mkldnn {torch.backends.mkldnn.is_available()}")
    for batch in (int(b) for b in args.batches.split(",") if b):
        bench_inference(ref, model, batch, args.iters if batch <= 4 else args.batch_iters,
                        args.compile)
    if not args.skip_train:
        bench_training(ref, model, spec, args.tuples, args.negatives, args.train_iters)


if __name__ == "__main__":
    main()
