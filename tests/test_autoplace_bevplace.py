"""AutoPlace's dynamic point removal and BEVPlace++'s rotation-equivariant encoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from mpr_autoplace.static_bev import StaticRadarBEV, radial_speed
from mpr_bevplace.equivariant import RotationEquivariantEncoder
from mpr_netvlad.netvlad import NetVLAD

from mpr.frames import PointCloud

FIELDS = ("x", "y", "z", "rcs", "vx_comp", "vy_comp")


def radar(rows: list[tuple[float, ...]]) -> PointCloud:
    return PointCloud(np.asarray(rows, dtype=np.float32), FIELDS)


def test_radial_speed_is_the_velocity_along_the_ray() -> None:
    # A point ahead moving away at 3 m/s; one to the left moving sideways (radial 0);
    # one at 45 degrees moving along +x at 2 m/s: radial 2 cos 45.
    cloud = radar([(10, 0, 0, 5, 3, 0), (0, 10, 0, 5, 4, 0), (5, 5, 0, 5, 2, 0)])
    np.testing.assert_allclose(radial_speed(cloud), [3.0, 0.0, 2 * np.sqrt(0.5)], atol=1e-6)


def test_moving_points_are_removed_before_the_bev() -> None:
    rep = StaticRadarBEV(rows=8, cols=8, max_range=40.0, max_radial_speed=0.5)
    cloud = radar([(10, 0, 0, 5, 3, 0), (0, 10, 0, 5, 4, 0)])
    assert len(rep.static_points(cloud).points) == 1
    image = rep.render(cloud)
    # The static point (0, 10): row (40 - 0) * 8 / 80 = 4, col (40 - 10) * 8 / 80 = 3.
    assert image.shape == (1, 8, 8)
    assert np.count_nonzero(image) == 1 and image[0, 4, 3] > 0
    keep_all = StaticRadarBEV(rows=8, cols=8, max_range=40.0, max_radial_speed=-1)
    assert np.count_nonzero(keep_all.render(cloud)) == 2


def test_missing_velocity_fields_are_named() -> None:
    cloud = PointCloud(np.zeros((3, 3), np.float32), ("x", "y", "z"))
    with pytest.raises(Exception, match="vx_comp, vy_comp"):
        StaticRadarBEV().render(cloud)


def test_quarter_turns_of_the_bev_turn_the_features_and_keep_the_descriptor() -> None:
    torch.manual_seed(0)
    enc = RotationEquivariantEncoder(channels=[8, 16], pools=2, input_shape=(1, 32, 32)).eval()
    vlad = NetVLAD(clusters=4, dim=16, in_channels=enc.out_channels).eval()
    x = torch.rand(2, 1, 32, 32)
    with torch.no_grad():
        base = enc(x)
        for r in (1, 2, 3):
            turned = enc(torch.rot90(x, r, dims=(2, 3)))
            torch.testing.assert_close(turned, torch.rot90(base, r, dims=(2, 3)))
            torch.testing.assert_close(vlad(turned), vlad(base), rtol=1e-4, atol=1e-5)


def test_a_plain_cnn_is_not_equivariant() -> None:
    torch.manual_seed(0)
    enc = RotationEquivariantEncoder(channels=[8], pools=0, rotations=1, input_shape=(1, 16, 16))
    x = torch.rand(1, 1, 16, 16)
    with torch.no_grad():
        assert not torch.allclose(enc.eval()(torch.rot90(x, 1, (2, 3))),
                                  torch.rot90(enc(x), 1, (2, 3)))


def test_a_non_square_input_is_refused_for_quarter_turns() -> None:
    with pytest.raises(Exception, match="square"):
        RotationEquivariantEncoder(input_shape=(1, 32, 64))


@pytest.mark.parametrize("side", [32, 33])
@pytest.mark.parametrize("mode", ["train", "eval"])
def test_the_resnet_backbone_is_exactly_equivariant(mode: str, side: int) -> None:
    # the trunk alone is not (its strided grid moves under a turn), the maximum over the
    # turns is, in training mode (batch statistics) too
    torch.manual_seed(0)
    enc = RotationEquivariantEncoder(backbone="resnet", stages=3, width=8,
                                     input_shape=(1, side, side))
    getattr(enc, mode)()
    x = torch.rand(3, 1, side, side)
    with torch.no_grad():
        base = enc(x)
        assert base.shape[:2] == (3, enc.out_channels)
        for r in (1, 2, 3):
            turned = enc(torch.rot90(x, r, dims=(2, 3)))
            torch.testing.assert_close(turned, torch.rot90(base, r, dims=(2, 3)),
                                       rtol=0, atol=0)
        trunk = enc.cnn.eval()
        assert not torch.allclose(trunk(torch.rot90(x, 1, (2, 3))),
                                  torch.rot90(trunk(x), 1, (2, 3)), atol=1e-4)


def test_an_unknown_backbone_is_named() -> None:
    with pytest.raises(Exception, match="backbone must be one of conv, resnet, got 'vgg'"):
        RotationEquivariantEncoder(backbone="vgg", input_shape=(1, 33, 33))  # type: ignore[arg-type]
