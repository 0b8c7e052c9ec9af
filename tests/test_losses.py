"""The triplet losses and structure_aware against hand-computed values."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from mpr_distillation.structure_aware import StructureAwareLoss, triplet_angles
from mpr_distillation.triplet import LazyTripletLoss, TripletLoss

from mpr.errors import RecipeError, TrainingError


def test_lazy_triplet_hand_computed():
    # one tuple in 2-D: q=(0,0), p=(1,0) -> d_p = 1; negatives at squared distances 4 and 1.21
    d = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.1]]])
    loss = LazyTripletLoss(margin=0.5)({"descriptor": d}, epoch=1)
    assert loss.item() == pytest.approx(max(0.5 + 1 - 4, 0.5 + 1 - 1.21, 0.0))  # 0.29
    easy = torch.tensor([[[0.0, 0.0], [0.1, 0.0], [3.0, 0.0]]])
    hard = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.1]]])  # hinge 0.29
    batch = torch.cat([hard, easy])  # the easy tuple contributes 0; the batch mean halves it
    loss = LazyTripletLoss(margin=0.5)({"descriptor": batch}, epoch=1)
    assert loss.item() == pytest.approx(0.29 / 2)


def test_lazy_triplet_uses_the_chosen_key():
    d = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.1]]])
    far = torch.tensor([[[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]]])
    loss = LazyTripletLoss(on="radar")({"descriptor": far, "radar": d}, epoch=1)
    assert loss.item() == pytest.approx(0.5 + 1 - 1.21)
    with pytest.raises(TrainingError, match="no descriptor 'fusion'"):
        LazyTripletLoss(on="fusion")({"descriptor": d}, epoch=1)


def test_triplet_mean_over_negatives_hand_computed():
    # hinges 0.5 + 1 - 4 -> 0 and 0.5 + 1 - 1.21 = 0.29: the mean over the two negatives
    d = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [0.0, 1.1]]])
    assert TripletLoss(margin=0.5)({"descriptor": d}).item() == pytest.approx(0.29 / 2)
    same = LazyTripletLoss(margin=0.5, reduction="mean")({"descriptor": d})
    assert same.item() == pytest.approx(0.29 / 2)
    assert TripletLoss(margin=0.5, reduction="max")({"descriptor": d}).item() == pytest.approx(0.29)


def test_triplet_mean_scores_collapse_above_a_separating_model():
    # one look-alike negative closer than the positive, nine far ones: the hardest-negative loss
    # prefers the collapsed model (its margin) to this one; the mean prefers this one
    q, p = [0.0, 0.0], [0.5, 0.0]
    d = torch.tensor([[q, p, [0.0, 0.3]] + [[2.0, 0.0]] * 9])
    collapsed = torch.zeros_like(d)
    for loss, prefers_collapse in ((LazyTripletLoss(0.5), True), (TripletLoss(0.5), False)):
        assert bool(loss({"descriptor": collapsed}) < loss({"descriptor": d})) is prefers_collapse


def test_triplet_rejects_an_unknown_reduction():
    with pytest.raises(RecipeError, match="reduction must be one of max, mean, got 'sum'"):
        TripletLoss(reduction="sum")  # type: ignore[arg-type]


def test_triplet_angles_hand_computed():
    # a right angle at the query: q=(0,0), p=(1,0), n=(0,1)
    t = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    a = triplet_angles(t).reshape(3, 3, 3)
    assert a[0, 1, 2].item() == pytest.approx(0.0, abs=1e-7)  # 90 deg at q
    assert a[1, 0, 2].item() == pytest.approx(math.cos(math.pi / 4))  # 45 deg at p
    assert a[0, 1, 1].item() == pytest.approx(1.0) and a[0, 0, 1].item() == 0.0


def test_structure_aware_hand_computed():
    teacher = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    student = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]], requires_grad=True)
    loss = StructureAwareLoss(beta=0.0002)({"fusion": teacher, "radar": student}, epoch=1)

    # by hand: angles of both triangles, smooth-L1 (beta 1) hinged at 0.0002, mean of non-zero
    def angles(pts):
        out = []
        for i in range(3):
            for j in range(3):
                for k in range(3):
                    u, v = pts[j] - pts[i], pts[k] - pts[i]
                    nu, nv = u.norm(), v.norm()
                    out.append(0.0 if nu == 0 or nv == 0 else float(u @ v / (nu * nv)))
        return torch.tensor(out)

    diff = (angles(student[0].detach()) - angles(teacher[0])).abs()
    huber = torch.where(diff < 1, 0.5 * diff**2, diff - 0.5)
    terms = (huber - 0.0002).clamp(min=0)
    expected = terms[terms > 0].mean()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    loss.backward()
    assert student.grad is not None and student.grad.abs().sum() > 0


def test_structure_aware_detaches_the_teacher_and_is_zero_for_equal_structure():
    torch.manual_seed(0)
    teacher = torch.randn(4, 12, 8, requires_grad=True)
    student = F.normalize(teacher.detach() * 2.0, dim=-1)  # different structure
    loss = StructureAwareLoss()({"fusion": teacher, "radar": student.requires_grad_()}, 1)
    loss.backward()
    assert teacher.grad is None
    same = teacher.detach() * 3.0 + 1.0  # similar triangles: identical angles
    zero = StructureAwareLoss()({"fusion": teacher, "radar": same}, 1)
    assert zero.item() == pytest.approx(0.0, abs=1e-6)


def test_structure_aware_decay_and_settings():
    loss = StructureAwareLoss(decay="sigmoid")
    factors = [round(loss.weight_factor(e), 3) for e in range(1, 6)]
    assert factors == [0.982, 0.953, 0.881, 0.731, 0.5]
    assert StructureAwareLoss().weight_factor(7) == 1.0
    with pytest.raises(RecipeError, match="decay must be one of"):
        StructureAwareLoss(decay="linear")
    with pytest.raises(TrainingError, match="2 \\+ k"):
        StructureAwareLoss()({"fusion": torch.zeros(2, 2, 4), "radar": torch.zeros(2, 2, 4)}, 1)
