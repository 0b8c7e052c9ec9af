from __future__ import annotations

import pytest

from mpr.errors import RegistryError
from mpr.registry import KINDS, Registries, Registry


class Widget:
    def __init__(self, size: int = 3, label: str = "w") -> None:
        self.size, self.label = size, label


def test_every_kind_has_a_registry() -> None:
    reg = Registries()
    for kind in ("representations", "encoders", "fusers", "aggregators", "losses",
                 "datasets", "augmentations"):
        assert kind in KINDS
        assert isinstance(getattr(reg, kind), Registry)
    with pytest.raises(AttributeError, match="did you mean encoders"):
        _ = reg.encoder


def test_register_get_list_build() -> None:
    r: Registry[Widget] = Registry("encoders")
    r.register("widget", Widget, plugin="p1")

    @r.register("wide_widget", plugin="p1")
    class Wide(Widget):
        pass

    assert r.get("widget") is Widget
    assert r.list() == ["wide_widget", "widget"]
    assert r.list("wide*") == ["wide_widget"]
    built = r.build({"name": "widget", "size": 7})
    assert (built.size, built.label) == (7, "w")
    assert set(r.entry("widget").settings()) == {"size", "label"}
    assert r.entry("widget").settings()["size"].annotation is int


def test_duplicate_names_both_plugins() -> None:
    r: Registry[Widget] = Registry("encoders")
    r.register("widget", Widget, plugin="first_plugin")
    with pytest.raises(RegistryError, match="first_plugin.*second_plugin"):
        r.register("widget", Widget, plugin="second_plugin")


def test_unknown_name_and_setting_suggest() -> None:
    r: Registry[Widget] = Registry("aggregators")
    r.register("netvlad", Widget, plugin="p")
    with pytest.raises(RegistryError, match="did you mean netvlad"):
        r.get("netvlda")
    with pytest.raises(RegistryError, match="did you mean size"):
        r.build({"name": "netvlad", "sise": 2})


def test_injected_only_where_accepted() -> None:
    r: Registry[Widget] = Registry("encoders")
    r.register("widget", Widget, plugin="p")
    w = r.build({"name": "widget"}, size=11, in_channels=3)
    assert w.size == 11
    w = r.build({"name": "widget", "size": 2}, size=11)
    assert w.size == 2


def test_scoped_registration_is_attributed() -> None:
    reg = Registries()
    reg.scoped("plug_a").losses.register("l1", Widget)
    assert reg.losses.entry("l1").plugin == "plug_a"
    assert reg.components_of("plug_a") == {"losses": ["l1"]}
