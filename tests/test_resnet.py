"""The resnet encoder: shapes, torchvision-compatible names, pretrained loading."""

from __future__ import annotations

import pytest
import torch
from mpr_resnet.encoder import ResNetEncoder, output_grid

from mpr.errors import MprError, RegistryError

BLOCKS18 = (2, 2, 2, 2)


def torchvision_resnet18_state(seed: int = 0) -> dict[str, torch.Tensor]:
    """A random state_dict with torchvision resnet18's exact key names and shapes."""
    g = torch.Generator().manual_seed(seed)
    state: dict[str, torch.Tensor] = {}

    def bn(prefix: str, c: int) -> None:
        state[f"{prefix}.weight"] = torch.rand(c, generator=g) + 0.5
        state[f"{prefix}.bias"] = torch.randn(c, generator=g) * 0.1
        state[f"{prefix}.running_mean"] = torch.randn(c, generator=g) * 0.1
        state[f"{prefix}.running_var"] = torch.rand(c, generator=g) + 0.5
        state[f"{prefix}.num_batches_tracked"] = torch.tensor(7)

    def conv(cout: int, cin: int, k: int) -> torch.Tensor:
        return torch.randn(cout, cin, k, k, generator=g) / (cin * k * k) ** 0.5

    state["conv1.weight"] = conv(64, 3, 7)
    bn("bn1", 64)
    cin = 64
    for i, n in enumerate(BLOCKS18):
        cout = 64 * 2**i
        for j in range(n):
            p = f"layer{i + 1}.{j}"
            c_first = cin if j == 0 else cout
            state[f"{p}.conv1.weight"] = conv(cout, c_first, 3)
            bn(f"{p}.bn1", cout)
            state[f"{p}.conv2.weight"] = conv(cout, cout, 3)
            bn(f"{p}.bn2", cout)
            if j == 0 and (i > 0):
                state[f"{p}.downsample.0.weight"] = conv(cout, cin, 1)
                bn(f"{p}.downsample.1", cout)
        cin = cout
    state["fc.weight"] = torch.randn(1000, 512, generator=g)
    state["fc.bias"] = torch.randn(1000, generator=g)
    return state


def test_output_shapes_match_the_lrfusionpr_grids():
    lidar = ResNetEncoder(stages=4, in_channels=1).eval()
    radar = ResNetEncoder(stages=2, in_channels=1, stem_relu=False).eval()
    with torch.no_grad():
        assert lidar(torch.rand(1, 1, 200, 900)).shape == (1, 512, 7, 29)
        assert radar(torch.rand(1, 1, 50, 225)).shape == (1, 128, 7, 29)
    assert lidar.out_channels == 512 and radar.out_channels == 128
    assert output_grid(200, 900, 4) == (7, 29) == output_grid(50, 225, 2)


def test_depth_width_and_stage_settings():
    enc = ResNetEncoder(depth=34, stages=3, width=16, in_channels=2)
    assert [len(layer) for layer in enc.layers()] == [3, 4, 6]
    assert enc.out_channels == 64
    assert enc(torch.rand(2, 2, 64, 64)).shape == (2, 64, 4, 4)
    with pytest.raises(RegistryError, match="stages must be 1..4"):
        ResNetEncoder(stages=5)
    with pytest.raises(RegistryError, match="depth"):
        ResNetEncoder(depth=50)


def test_parameter_names_are_torchvision_names():
    names = set(ResNetEncoder(stages=4, in_channels=3).state_dict())
    expected = {k for k in torchvision_resnet18_state() if not k.startswith("fc.")}
    assert names == expected


def test_stem_relu_quirk_changes_the_output():
    torch.manual_seed(0)
    a = ResNetEncoder(stages=1).eval()
    b = ResNetEncoder(stages=1, stem_relu=False).eval()
    b.load_state_dict(a.state_dict())
    x = torch.rand(1, 1, 32, 32)
    with torch.no_grad():
        assert not torch.allclose(a(x), b(x))


def test_positional_embedding_is_sized_from_input_shape():
    enc = ResNetEncoder(stages=2, positional_embedding=True, input_shape=(1, 50, 225)).eval()
    position = enc.position
    assert position is not None
    assert position.row_embed.weight.shape == (7, 64)
    assert position.col_embed.weight.shape == (29, 64)
    x = torch.rand(1, 1, 50, 225)
    with torch.no_grad():
        with_position = enc(x)
        enc.position = None
        without = enc(x)
        emb = position.embedding()
    assert torch.allclose(with_position, without + emb, atol=1e-6)
    # column embedding first, then row embedding
    assert torch.equal(emb[:64, 3, 5], position.col_embed.weight[5])
    assert torch.equal(emb[64:, 3, 5], position.row_embed.weight[3])
    with pytest.raises(RegistryError, match="input shape"):
        ResNetEncoder(positional_embedding=True)


def test_pretrained_one_channel_equals_repeated_rgb(tmp_path):
    state = torchvision_resnet18_state()
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    mono = ResNetEncoder(stages=4, in_channels=1, pretrained=str(path)).eval()
    rgb = ResNetEncoder(stages=4, in_channels=3, pretrained=str(path)).eval()
    assert torch.equal(rgb.conv1.weight, state["conv1.weight"])
    assert torch.equal(rgb.layer4[1].bn2.running_var, state["layer4.1.bn2.running_var"])
    x = torch.rand(2, 1, 64, 96)
    with torch.no_grad():
        assert torch.allclose(mono(x), rgb(x.repeat(1, 3, 1, 1)), rtol=1e-5, atol=1e-5)


def test_pretrained_partial_trunk_ignores_later_stages(tmp_path):
    path = tmp_path / "resnet18.pth"
    state = torchvision_resnet18_state(1)
    torch.save(state, path)
    enc = ResNetEncoder(stages=2, stem_relu=False, pretrained=str(path))
    assert torch.equal(enc.layer2[0].downsample[0].weight, state["layer2.0.downsample.0.weight"])


def test_pretrained_errors_name_the_file_and_key(tmp_path):
    state = torchvision_resnet18_state()
    bad = dict(state)
    bad["layer1.0.conv2.weight"] = torch.zeros(64, 64, 1, 1)
    path = tmp_path / "bad.pth"
    torch.save(bad, path)
    with pytest.raises(MprError, match=r"bad\.pth.*layer1\.0\.conv2\.weight.*\(64, 64, 3, 3\)"):
        ResNetEncoder(pretrained=str(path))
    missing = {k: v for k, v in state.items() if k != "layer3.1.bn1.weight"}
    torch.save(missing, path)
    with pytest.raises(MprError, match="layer3.1.bn1.weight"):
        ResNetEncoder(pretrained=str(path))
    with pytest.raises(MprError, match="not found"):
        ResNetEncoder(pretrained=str(tmp_path / "nope.pth"))


def test_repeat_input_feeds_identical_channels_to_an_rgb_stem(tmp_path):
    path = tmp_path / "resnet18.pth"
    torch.save(torchvision_resnet18_state(2), path)
    repeated = ResNetEncoder(stages=2, repeat_input=3, pretrained=str(path)).eval()
    summed = ResNetEncoder(stages=2, pretrained=str(path)).eval()
    assert repeated.conv1.weight.shape[1] == 3 and summed.conv1.weight.shape[1] == 1
    x = torch.rand(1, 1, 50, 225)
    with torch.no_grad():
        assert torch.allclose(repeated(x), summed(x), rtol=1e-5, atol=1e-5)
