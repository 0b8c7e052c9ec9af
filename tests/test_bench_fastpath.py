"""The fast inference path (``mpr.fastpath``): the ``auto`` precision policy, batch-norm
folding, bf16 weights, and the descriptors it gives against fp32."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from mpr_lrfusionpr.architecture import default_recipe
from torch import nn

from mpr import fastpath
from mpr.errors import RecipeError
from mpr.fastpath import (
    COSINE_THRESHOLD,
    InferenceModel,
    conv_bn_pairs,
    output_cosine,
    prepare_for_inference,
)
from mpr.inference import compute_descriptors
from mpr.model import build_model
from mpr.plugins import get_registries
from mpr.validate import build_spec

CPU = torch.device("cpu")


class ConvNet(nn.Module):
    """conv-bn-relu twice, a shortcut conv-bn, pooled into a normalised descriptor."""

    def __init__(self) -> None:
        super().__init__()
        self.conv1, self.bn1 = nn.Conv2d(1, 8, 3, padding=1, bias=False), nn.BatchNorm2d(8)
        self.conv2, self.bn2 = nn.Conv2d(8, 8, 3, padding=1, bias=False), nn.BatchNorm2d(8)
        self.shortcut = nn.Sequential(nn.Conv2d(1, 8, 1, bias=False), nn.BatchNorm2d(8))
        self.head = nn.Linear(8, 6)
        with torch.no_grad():
            for bn in (self.bn1, self.bn2, self.shortcut[1]):
                bn.running_mean.uniform_(-0.5, 0.5)
                bn.running_var.uniform_(0.5, 2.0)
                bn.weight.uniform_(0.5, 1.5)
                bn.bias.uniform_(-0.3, 0.3)

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        x = inputs["image"]
        y = F.relu(self.bn1(self.conv1(x)))
        y = F.relu(self.bn2(self.conv2(y)) + self.shortcut(x))
        return {"descriptor": F.normalize(self.head(y.mean((2, 3))), dim=1)}


class ConvOutputUsedTwice(ConvNet):
    """conv1's output feeds bn1 *and* the sum: folding bn1 into conv1 would change it."""

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        c = self.conv1(inputs["image"])
        y = F.relu(self.bn1(c)) + c
        return {"descriptor": F.normalize(self.head(y.mean((2, 3))), dim=1)}


class Cancels(nn.Module):
    """A linear layer whose output cancels to nothing once its weights round to bf16
    (1000 a - 999 a is a; in bf16 999 is 1000)."""

    def __init__(self) -> None:
        super().__init__()
        self.fc = nn.Linear(2, 2, bias=False)
        with torch.no_grad():
            self.fc.weight.copy_(torch.tensor([[1000.0, -999.0], [1.0, 1.0]]))

    def forward(self, inputs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {"descriptor": F.normalize(self.fc(inputs["pair"]), dim=1)}


def image_batch(n: int = 3) -> dict[str, torch.Tensor]:
    return {"image": torch.rand(n, 1, 12, 20, generator=torch.Generator().manual_seed(0))}


@pytest.fixture
def amx(monkeypatch: pytest.MonkeyPatch) -> None:
    """Pretend the CPU has AMX-BF16 (the policy under test, whatever this machine has)."""
    monkeypatch.setattr(fastpath, "cpu_has_amx_bf16", lambda: True)


def test_auto_is_fp32_where_the_cpu_has_no_amx(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(fastpath, "cpu_has_amx_bf16", lambda: False)
    model = ConvNet().eval()
    runner = prepare_for_inference(model, CPU, "auto", sample=image_batch())
    assert runner.choice is not None and runner.choice.precision == "fp32"
    assert "AMX" in runner.choice.reason and runner.module is model
    with torch.no_grad():
        want = model(image_batch())["descriptor"]
    assert torch.equal(runner(image_batch())["descriptor"], want)


def test_auto_is_fp32_when_bf16_outputs_differ(amx: None) -> None:
    pair = {"pair": torch.rand(4, 1).repeat(1, 2) * 0.5 + 0.5}
    runner = prepare_for_inference(Cancels().eval(), CPU, "auto", sample=pair)
    assert runner.choice is not None and runner.choice.precision == "fp32"
    assert runner.choice.cosine is not None and runner.choice.cosine < COSINE_THRESHOLD
    assert "differ from fp32" in runner.choice.reason
    got = runner(pair)["descriptor"]
    exact = F.normalize(pair["pair"] * torch.tensor([1.0, 2.0]))  # (a, 2a) / |(a, 2a)|
    np.testing.assert_allclose(got.numpy(), exact.numpy(), atol=1e-3)
    forced = prepare_for_inference(Cancels().eval(), CPU, "bf16", sample=pair)
    assert forced.precision == "bf16"  # asked for explicitly: no check, the user's call
    assert output_cosine({"d": forced(pair)["descriptor"]}, {"d": got}) < COSINE_THRESHOLD


def test_auto_keeps_bf16_when_it_matches(amx: None) -> None:
    model = ConvNet().eval()
    runner = prepare_for_inference(model, CPU, "auto", sample=image_batch())
    assert runner.choice is not None and runner.choice.precision == "bf16", runner.choice
    assert runner.choice.cosine is not None and runner.choice.cosine >= COSINE_THRESHOLD
    assert runner.folded == 3 and runner.channels_last and runner.module is not model
    assert runner.module.conv1.weight.dtype == torch.bfloat16  # cast once, not per call
    assert model.conv1.weight.dtype == torch.float32 and isinstance(model.bn1, nn.BatchNorm2d)
    out = runner(image_batch(2))["descriptor"]
    assert out.dtype == torch.float32 and out.shape == (2, 6)


def test_batch_norm_folding_is_checked_against_the_model(amx: None) -> None:
    pairs, _ = conv_bn_pairs(ConvNet().eval(), image_batch())
    assert sorted(pairs) == [("conv1", "bn1"), ("conv2", "bn2"), ("shortcut.0", "shortcut.1")]
    risky = ConvOutputUsedTwice().eval()
    assert ("conv1", "bn1") in conv_bn_pairs(risky, image_batch())[0]
    runner = prepare_for_inference(risky, CPU, "bf16", sample=image_batch())
    assert runner.folded == 0  # the folded copy changed the outputs, so it was dropped
    with torch.no_grad():
        want = risky(image_batch())
    assert output_cosine(want, runner(image_batch())) >= COSINE_THRESHOLD


def test_inference_takes_auto_and_rejects_unknown_precisions(amx: None) -> None:
    class Images:
        def images(self, ids: Sequence[str]) -> dict[str, np.ndarray]:
            rng = np.random.default_rng([int(i) for i in ids])
            return {"image": rng.random((len(ids), 1, 12, 20), dtype=np.float32)}

    model = ConvNet().eval()
    ids = [str(i) for i in range(5)]
    fp32 = compute_descriptors(model, Images(), ids, batch_size=2, device="cpu")
    auto = compute_descriptors(model, Images(), ids, batch_size=2, device="cpu", precision="auto")
    cos = (fp32 * auto).sum(1) / np.linalg.norm(auto, axis=1)
    assert auto.shape == (5, 6) and cos.min() >= COSINE_THRESHOLD
    with pytest.raises(RecipeError, match="fp32, bf16, auto"):
        InferenceModel(model, CPU, "fp16")


def test_paper_model_bf16_descriptors_match_fp32(amx: None) -> None:
    """``auto`` on the paper-size model, batch 1, bf16 taken as available: bf16 (folded batch
    norms, bf16 weights, channels-last) passes the check, every output within cosine 0.9999
    of fp32."""
    torch.manual_seed(0)
    model = build_model(build_spec(default_recipe(), get_registries())).eval()
    batch = {"lidar": torch.rand(1, 1, 200, 900), "radar": torch.rand(1, 1, 50, 225)}
    with torch.no_grad():
        want = model(batch)
    runner = prepare_for_inference(model, CPU, "auto", sample=batch)
    assert runner.choice is not None and runner.choice.precision == "bf16", runner.choice
    assert runner.folded == 30  # every batch norm of both ResNets
    got = runner(batch)
    assert set(got) == {"fusion", "radar", "descriptor"}
    assert output_cosine(want, got) >= COSINE_THRESHOLD
    # the stems sum their weights over the reference's three input copies instead
    stems = [enc.conv1 for enc in runner.module.encoders.values()]
    assert [c.in_channels for c in stems] == [1, 1] and model.encoders["lidar"].repeat_input == 3


def test_a_resnet_stem_fed_repeated_input_folds_it_into_its_weights() -> None:
    from mpr_resnet.encoder import ResNetEncoder

    torch.manual_seed(0)
    encoder = ResNetEncoder(depth=18, stages=2, width=8, in_channels=2, repeat_input=3).eval()
    x = torch.rand(2, 2, 32, 64)
    with torch.no_grad():
        want = encoder(x)
        assert encoder.simplify_for_inference() and not encoder.simplify_for_inference()
        got = encoder(x)
    assert encoder.conv1.weight.shape[1] == 2 and encoder.repeat_input == 1
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("precision", ["fp32", "bf16"])
def test_compiling_freezes_the_weights_so_onednn_gets_them_packed(
    amx: None, precision: str
) -> None:
    from torch._dynamo.utils import counters

    if precision == "bf16" and not torch.ops.mkldnn._is_mkldnn_bf16_supported():
        pytest.skip("oneDNN has no bf16 kernels on this CPU (it packs bf16 weights only where "
                    "it has)")
    counters.clear()
    runner = prepare_for_inference(ConvNet().eval(), CPU, precision, sample=image_batch(2),
                                   compile=True)  # fmt: skip
    if "failed" in runner.compile_note:
        pytest.skip(runner.compile_note)
    # only weights that are constants of the graph are packed (and ReLUs fused into them)
    assert counters["inductor"]["mkldnn_conv_weight_pack_matcher_count"] >= 3


@pytest.mark.slow
def test_compiled_runner_pads_a_short_last_batch(amx: None) -> None:
    model = ConvNet().eval()
    runner = prepare_for_inference(model, CPU, "bf16", sample=image_batch(4), compile=True)
    if "failed" in runner.compile_note:
        pytest.skip(runner.compile_note)
    with torch.no_grad():
        want = model(image_batch(3))
    got = runner(image_batch(3))
    assert got["descriptor"].shape == (3, 6)
    assert output_cosine(want, got) >= COSINE_THRESHOLD


def test_ctrl_c_during_a_compiled_call_is_not_lost() -> None:
    import os
    import signal

    from mpr.fastpath import _frozen

    def swallowing_call() -> int:
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
        except KeyboardInterrupt:
            pass  # what a weakref callback inside the compiler does with it
        return 1

    before = signal.getsignal(signal.SIGINT)  # SIG_IGN in a run started in the background
    with pytest.raises(KeyboardInterrupt):
        _frozen(swallowing_call)()
    assert _frozen(lambda: 2)() == 2  # no signal: the result, and the handlers put back
    assert signal.getsignal(signal.SIGINT) is before
