"""How the reference LRFusionPR module's state_dict keys map onto an mpr model's keys."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from mpr.errors import RecipeError

#: Reference prefixes that hold the LiDAR / radar encoders (torchvision names below them).
LIDAR_ENCODER = ("conv1_l", "bn1_l", "layer1_l", "layer2_l", "layer3_l", "layer4_l")
RADAR_ENCODER = ("conv1_r", "bn1_r", "layer1_r", "layer2_r")
#: Reference NetVLAD keys present in the checkpoints but unused by the forward pass.
IGNORED_NETVLAD_CHILD = "bn2"


@dataclass(frozen=True)
class Roles:
    """Which recipe sensors and branches play the reference model's parts."""

    lidar: str
    radar: str
    fusion: str
    radar_branch: str


def find_roles(recipe: Mapping[str, Any]) -> Roles:
    """The fused two-sensor branch ([lidar, radar]) and the radar-only branch of a recipe."""
    branches = recipe.get("branches") or {}
    fused = [b for b, cfg in branches.items() if len(cfg.get("inputs") or []) == 2]
    if len(fused) != 1:
        raise RecipeError(
            "lrfusionpr converter: the recipe needs exactly one branch with inputs "
            f"[lidar, radar]; found {fused or 'none'} among {list(branches)}"
        )
    lidar, radar = branches[fused[0]]["inputs"]
    alone = [b for b, cfg in branches.items() if list(cfg.get("inputs") or []) == [radar]]
    if len(alone) != 1:
        raise RecipeError(
            f"lrfusionpr converter: the recipe needs one branch with inputs ['{radar}'] (the "
            f"distillation branch); found {alone or 'none'}"
        )
    return Roles(lidar, radar, fused[0], alone[0])


def target_key(key: str, roles: Roles) -> str | None:
    """The mpr model key of one reference key; None for keys that are deliberately dropped.

    Raises ``KeyError`` for keys the reference model does not have.
    """
    head, _, rest = key.partition(".")
    if head in LIDAR_ENCODER or head in RADAR_ENCODER:
        sensor = roles.lidar if head in LIDAR_ENCODER else roles.radar
        return f"encoders.{sensor}.{head[:-2]}.{rest}"
    if head in ("pos_emb_l", "pos_emb_r"):
        sensor = roles.lidar if head == "pos_emb_l" else roles.radar
        return f"encoders.{sensor}.position.{rest}"
    fusion = {
        "conv_align_l": "align",
        "encoder_radar": "radar_queries",
        "encoder_lidar": "lidar_queries",
        "norm1": "radar_norm",
        "norm2": "lidar_norm",
    }
    if head in fusion:
        return f"fusers.{roles.fusion}.{fusion[head]}.{rest}"
    if head in ("net_vlad", "net_vlad_r"):
        if rest.partition(".")[0] == IGNORED_NETVLAD_CHILD:
            return None
        branch = roles.fusion if head == "net_vlad" else roles.radar_branch
        return f"aggregators.{branch}.{rest}"
    raise KeyError(key)
