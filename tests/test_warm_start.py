"""``train.init_from``: modules copied from another run's checkpoint, with clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from mpr.checkpoint import save_checkpoint
from mpr.errors import RecipeError
from mpr.training.warm_start import start_modules_from


class Toy(nn.Module):
    def __init__(self, width: int = 4, fused: bool = True) -> None:
        super().__init__()
        self.encoders = nn.ModuleDict({"radar": nn.Linear(3, width)})
        branches = {"radar": nn.Linear(width, 2)}
        if fused:
            branches["fusion"] = nn.Linear(width, 2)
        self.aggregators = nn.ModuleDict(branches)


def saved(model: nn.Module, path: Path) -> Path:
    return save_checkpoint(path, {"recipe": {"name": "toy"}, "model": model.state_dict(),
                                  "epoch": 3})


def test_the_named_modules_are_copied_and_nothing_else(tmp_path: Path) -> None:
    torch.manual_seed(0)
    radar_only = Toy(fused=False)
    ckpt = saved(radar_only, tmp_path / "radar.pt")
    torch.manual_seed(1)
    fused = Toy()
    fusion_before = fused.aggregators["fusion"].weight.detach().clone()
    count = start_modules_from(fused, ckpt, ["encoders.radar", "aggregators.radar"])
    assert count == 4  # two weights and two biases
    for name in ("encoders", "aggregators"):
        for key, value in getattr(radar_only, name)["radar"].state_dict().items():
            assert torch.equal(getattr(fused, name)["radar"].state_dict()[key], value)
    assert torch.equal(fused.aggregators["fusion"].weight, fusion_before)


@pytest.mark.parametrize(("modules", "words"), [
    ([], r"train\.init_from\.modules: name the modules"),
    (["aggregators.fusion"], r"no module 'aggregators\.fusion' in .*radar\.pt; its modules: "
                             r"aggregators\.radar, encoders\.radar"),
    (["encoders.lidar"], r"no module 'encoders\.lidar'"),
])
def test_a_module_that_is_not_on_both_sides_is_named(tmp_path: Path, modules: list[str],
                                                     words: str) -> None:
    ckpt = saved(Toy(fused=False), tmp_path / "radar.pt")
    with pytest.raises(RecipeError, match=words):
        start_modules_from(Toy(), ckpt, modules)


def test_other_shapes_and_missing_files_are_refused(tmp_path: Path) -> None:
    ckpt = saved(Toy(width=8, fused=False), tmp_path / "wide.pt")
    with pytest.raises(RecipeError, match=r"encoders\.radar\.weight is \(8, 3\) in .* but "
                                          r"\(4, 3\) in the model"):
        start_modules_from(Toy(), ckpt, ["encoders.radar"])
    with pytest.raises(RecipeError, match=r"train\.init_from\.checkpoint: no file"):
        start_modules_from(Toy(), tmp_path / "gone.pt", ["encoders.radar"])
