"""Model assembly works for any number of sensors and branches, with no sensor named."""

from __future__ import annotations

import copy

import pytest
import torch
from toys.model import toy_recipe, toy_registries

from mpr.errors import RecipeError
from mpr.model import build_model, dummy_inputs
from mpr.validate import build_spec


def spec_of(recipe: dict):  # noqa: ANN201
    return build_spec(recipe, toy_registries())


def test_three_sensors_three_branches() -> None:
    spec = spec_of(toy_recipe())
    model = build_model(spec)
    assert model.sensors == ["a", "b", "c"]
    assert set(model.fusers) == {"ab", "abc"} and set(model.aggregators) == {"ab", "c", "abc"}
    # fusers and aggregators were told the shapes of what they receive
    assert model.fusers["ab"].in_shapes == [(4, 4, 8), (3, 4, 8)]
    assert model.aggregators["ab"].in_shape == (7, 4, 8)
    out = model(dummy_inputs(spec, batch=3))
    assert out["ab"].shape == (3, 6) and out["c"].shape == (3, 5) and out["abc"].shape == (3, 4)
    assert out["descriptor"].shape == (3, 11)
    inputs = {k: torch.randn_like(v) for k, v in dummy_inputs(spec, 2).items()}
    out = model(inputs)
    for branch in ("ab", "c", "abc"):
        assert torch.allclose(out[branch].norm(dim=1), torch.ones(2), atol=1e-5)
    assert torch.equal(out["descriptor"], torch.cat([out["ab"], out["c"]], dim=1))


def test_branch_weight_scales_its_part_of_the_descriptor_only() -> None:
    recipe = copy.deepcopy(toy_recipe())
    recipe["branches"]["ab"]["weight"] = 0.25
    spec = spec_of(recipe)
    assert spec.to_mapping()["branches"]["ab"]["weight"] == 0.25
    assert "weight" not in spec.to_mapping()["branches"]["c"]  # not given, at its default
    assert spec.to_mapping(full=True)["branches"]["c"]["weight"] == 1.0
    model = build_model(spec)
    inputs = {k: torch.randn_like(v) for k, v in dummy_inputs(spec, 2).items()}
    out = model(inputs)
    assert torch.allclose(out["ab"].norm(dim=1), torch.ones(2), atol=1e-5)  # branch unscaled
    assert torch.equal(out["descriptor"], torch.cat([0.25 * out["ab"], out["c"]], dim=1))
    trained = build_model(spec, weighted=False)  # what the trainer builds
    trained.load_state_dict(model.state_dict())
    assert torch.equal(trained(inputs)["descriptor"], torch.cat([out["ab"], out["c"]], dim=1))
    from mpr.mlflow_model import _as_place_model  # the served copy of a trained network

    assert _as_place_model(trained, spec).network.descriptor_weights == {"ab": 0.25}
    assert trained.descriptor_weights == {}


def test_single_sensor_single_branch() -> None:
    recipe = toy_recipe()
    recipe["branches"] = {"only": {"inputs": ["c"], "aggregator": {"name": "toy_agg"}}}
    recipe["descriptor"] = ["only"]
    spec = spec_of(recipe)
    model = build_model(spec)
    assert model.sensors == ["c"]  # undeclared-by-branches sensors are not built
    out = model(dummy_inputs(spec, 1))
    assert out["descriptor"].shape == (1, 8)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda r: r["branches"]["ab"].pop("fuser"), "inputs need a fuser"),
        (lambda r: r["branches"]["c"].update(fuser={"name": "toy_fuse"}), "one input has no"),
        (lambda r: r["branches"]["ab"].update(inputs=["a", "z"]), "sensor 'z' is not declared"),
        (lambda r: r.update(descriptor=["nope"]), "'nope' is not a branch"),
        (lambda r: r["branches"]["ab"].update(weight=0), "weight: must be a number above 0"),
        (lambda r: r["branches"]["ab"].update(weight="half"), "not 'half'"),
    ],
)
def test_bad_structures(edit, message: str) -> None:  # noqa: ANN001
    recipe = copy.deepcopy(toy_recipe())
    edit(recipe)
    with pytest.raises(RecipeError, match=message):
        build_model(spec_of(recipe))


def test_missing_inputs_named() -> None:
    spec = spec_of(toy_recipe())
    model = build_model(spec)
    inputs = dummy_inputs(spec, 1)
    del inputs["b"]
    with pytest.raises(KeyError, match="'b'"):
        model(inputs)


def _seeded(recipe: dict, seed: int = 0) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    return build_model(spec_of({**recipe, "seed": seed})).state_dict()


def test_per_module_init_gives_a_branch_the_same_start_in_every_model() -> None:
    full = {**copy.deepcopy(toy_recipe()), "init": "per_module"}
    alone = copy.deepcopy(full)
    alone["branches"] = {"c": full["branches"]["c"]}
    alone["descriptor"] = ["c"]
    a, b = _seeded(full), _seeded(alone)
    assert set(b) < set(a)
    assert all(torch.equal(a[k], b[k]) for k in b)  # encoders.c and aggregators.c
    other = _seeded(full, seed=1)
    assert not torch.equal(a["aggregators.c.fc.weight"], other["aggregators.c.fc.weight"])
    # the global generator: one module after another, so the branch alone starts elsewhere
    g_full, g_alone = _seeded(toy_recipe()), _seeded({**alone, "init": "global"})
    assert not torch.equal(g_full["encoders.c.conv.weight"], g_alone["encoders.c.conv.weight"])


def test_per_module_init_leaves_the_global_generator_alone() -> None:
    torch.manual_seed(3)
    expected = torch.rand(4)
    torch.manual_seed(3)
    build_model(spec_of({**toy_recipe(), "init": "per_module"}))
    assert torch.equal(torch.rand(4), expected)


def test_an_unknown_init_names_the_choices() -> None:
    with pytest.raises(RecipeError, match="init.*'random' is not one of global, per_module"):
        spec_of({**toy_recipe(), "init": "random"})
