"""The polar_cross_attention and concat fusers."""

from __future__ import annotations

import pytest
import torch
from mpr_polar_attention.concat import ConcatFuser
from mpr_polar_attention.cross_attention import PolarCrossAttention

from mpr.errors import RecipeError

SHAPES = [(64, 3, 5), (16, 3, 5)]


def _inputs(batch: int = 2) -> list[torch.Tensor]:
    torch.manual_seed(1)
    return [torch.randn(batch, *s) for s in SHAPES]


def test_cross_attention_follows_the_paper_formula():
    torch.manual_seed(0)
    fuser = PolarCrossAttention(
        dim=16, heads=4, positional_embedding=False, in_channels=[64, 16], in_shapes=SHAPES
    ).eval()
    lidar, radar = _inputs()
    with torch.no_grad():
        out = fuser([lidar, radar])
        aligned = fuser.align(lidar).flatten(2).transpose(1, 2)
        r = radar.flatten(2).transpose(1, 2)
        a = fuser.radar_queries(r, aligned, aligned)[0]
        b = fuser.lidar_queries(aligned, r, r)[0]
        enhanced = fuser.radar_norm(a) + fuser.lidar_norm(b)
    assert out.shape == (2, 80, 3, 5) and fuser.out_channels == 80
    assert torch.equal(out[:, :64], lidar)  # LiDAR tokens first, unchanged
    expected = enhanced.transpose(1, 2).reshape(2, 16, 3, 5)  # row-major tokens
    assert torch.allclose(out[:, 64:], expected, atol=1e-6)


def test_the_residual_option_adds_the_radar_tokens_to_the_enhanced_feature():
    torch.manual_seed(0)
    plain = PolarCrossAttention(dim=16, heads=4, in_channels=[64, 16], in_shapes=SHAPES).eval()
    torch.manual_seed(0)
    residual = PolarCrossAttention(dim=16, heads=4, residual=True, in_channels=[64, 16],
                                   in_shapes=SHAPES).eval()
    lidar, radar = _inputs()
    with torch.no_grad():
        base, out = plain([lidar, radar]), residual([lidar, radar])
    assert torch.equal(out[:, :64], base[:, :64])
    assert torch.allclose(out[:, 64:], base[:, 64:] + radar, atol=1e-6)


def test_positional_embeddings_are_added_before_attention():
    torch.manual_seed(0)
    fuser = PolarCrossAttention(
        dim=16, heads=4, positional_embedding=True, in_channels=[64, 16], in_shapes=SHAPES
    ).eval()
    assert fuser.position_lidar is not None and fuser.position_radar is not None
    assert fuser.position_lidar.col_embed.weight.shape == (5, 32)
    lidar, radar = _inputs()
    with torch.no_grad():
        out = fuser([lidar, radar])
    assert torch.allclose(out[:, :64], lidar + fuser.position_lidar.embedding(), atol=1e-6)


def test_radar_is_projected_when_dim_differs_and_ffn_is_optional():
    fuser = PolarCrossAttention(dim=32, heads=8, ffn_dim=64, in_channels=[64, 16], in_shapes=SHAPES)
    assert fuser.project_radar is not None and fuser.ffn is not None
    out = fuser(_inputs())
    assert out.shape == (2, 96, 3, 5)
    out.sum().backward()
    assert fuser.ffn[0].weight.grad is not None
    plain = PolarCrossAttention(dim=16, heads=4, in_channels=[64, 16], in_shapes=SHAPES)
    assert plain.ffn is None and plain.project_radar is None


def test_fusers_reject_mismatched_grids_and_bad_settings():
    with pytest.raises(RecipeError, match=r"same grid.*\(3, 5\).*\(4, 5\)"):
        PolarCrossAttention(in_channels=[64, 16], in_shapes=[(64, 3, 5), (16, 4, 5)])
    with pytest.raises(RecipeError, match="needs in_shapes"):
        PolarCrossAttention(positional_embedding=True, in_channels=[64, 16])
    with pytest.raises(RecipeError, match="exactly two inputs"):
        ConcatFuser(in_channels=[1, 2, 3])
    with pytest.raises(RecipeError, match="multiple of heads"):
        PolarCrossAttention(dim=10, heads=4, in_channels=[64, 16], in_shapes=SHAPES)


def test_concat_fuser_convolves_the_concatenation():
    fuser = ConcatFuser(in_channels=[64, 16], in_shapes=SHAPES)
    out = fuser(_inputs())
    assert out.shape == (2, 80, 3, 5) and fuser.out_channels == 80
    wide = ConcatFuser(out_channels=32, kernel_size=3, in_channels=[64, 16], in_shapes=SHAPES)
    assert wide(_inputs()).shape == (2, 32, 3, 5)
    assert wide.conv.weight.shape == (32, 80, 3, 3)
