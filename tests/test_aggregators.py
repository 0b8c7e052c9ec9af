"""The netvlad and gem aggregators."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from mpr_netvlad.gem import GeM
from mpr_netvlad.netvlad import NetVLAD


def _loupe_by_hand(agg: NetVLAD, x: torch.Tensor) -> torch.Tensor:
    """The documented forward, written with explicit loops over clusters."""
    b, c, h, w = x.shape
    k = agg.clusters
    tokens = x.permute(0, 2, 3, 1).reshape(b, h * w, c)  # row-major tokens
    out = []
    for i in range(b):
        a = torch.softmax(tokens[i] @ agg.cluster_weights + agg.cluster_biases, dim=1)  # N x K
        parts = []
        for j in range(k):
            res = (a[:, j : j + 1] * tokens[i]).sum(0) - a[:, j].sum() * agg.cluster_weights2[
                0, :, j
            ]
            parts.append(F.normalize(res, dim=0))
        vlad = torch.stack(parts, dim=1).reshape(c * k)  # feature-major: f * K + k
        v = F.normalize(vlad, dim=0) @ agg.hidden1_weights
        gate = torch.sigmoid(
            v @ agg.context_gating.gating_weights + agg.context_gating.gating_biases
        )
        out.append(v * gate)
    return torch.stack(out)


def test_netvlad_matches_the_documented_forward():
    torch.manual_seed(0)
    agg = NetVLAD(clusters=4, dim=8, in_channels=6)
    x = torch.randn(3, 6, 2, 5)
    with torch.no_grad():
        assert torch.allclose(agg(x), _loupe_by_hand(agg, x), atol=1e-5)
    assert agg(x).shape == (3, 8) and agg.out_dim == 8


def test_netvlad_parameter_names_and_shapes():
    shapes = {k: tuple(v.shape) for k, v in NetVLAD(64, 256, in_channels=640).state_dict().items()}
    assert shapes == {
        "cluster_weights": (640, 64),
        "cluster_biases": (64,),
        "cluster_weights2": (1, 640, 64),
        "hidden1_weights": (64 * 640, 256),
        "context_gating.gating_weights": (256, 256),
        "context_gating.gating_biases": (256,),
    }
    assert "context_gating.gating_weights" not in NetVLAD(gating=False).state_dict()


def test_netvlad_is_invariant_to_token_permutation():
    torch.manual_seed(0)
    agg = NetVLAD(clusters=8, dim=16, in_channels=4)
    x = torch.randn(2, 4, 3, 7)
    shifted = torch.roll(x, shifts=3, dims=-1)  # a yaw rotation of a polar map
    with torch.no_grad():
        assert torch.allclose(agg(x), agg(shifted), atol=1e-5)


def test_gem_pools_and_projects():
    x = torch.rand(2, 5, 3, 4) + 0.1
    gem = GeM(p=1.0, learn_p=False, in_channels=5)
    assert torch.allclose(gem(x), x.mean(dim=(-2, -1)), atol=1e-6)
    assert gem.out_dim == 5
    proj = GeM(dim=7, in_channels=5)
    assert proj(x).shape == (2, 7) and proj.out_dim == 7
    proj(x).sum().backward()
    assert proj.p.grad is not None
