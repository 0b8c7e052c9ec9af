"""Recipes: YAML with ``extends:`` chains, deep merge and ``--set a.b.c=value`` overrides.

Only ``yaml.safe_load`` is used and components are chosen by registered name, so a recipe can
never import or run arbitrary code.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import RecipeError

OVERRIDE_ORIGIN = "--set"


class RecipeLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with YAML 1.2 scalars, as users expect.

    ``5e-5`` is a float; only true/false are booleans (``on``, ``off``, ``yes``, ``no`` stay
    strings, so a setting called ``on`` works); ``!delete`` removes an inherited key.
    """


class _Delete:
    """Marks a key an extending recipe or an override removes."""

    def __repr__(self) -> str:
        return "!delete"

    def __copy__(self) -> _Delete:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> _Delete:
        return self


DELETE = _Delete()
RecipeLoader.add_constructor("!delete", lambda loader, node: DELETE)


RecipeLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
        |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
        |\.[0-9_]+(?:[eE][-+][0-9]+)?
        |[-+]?\.(?:inf|Inf|INF)
        |\.(?:nan|NaN|NAN))$""",
        re.X,
    ),
    list("-+0123456789."),
)


_BOOL = "tag:yaml.org,2002:bool"
RecipeLoader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag != _BOOL]
    for first, resolvers in RecipeLoader.yaml_implicit_resolvers.items()
}
RecipeLoader.add_implicit_resolver(
    _BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)


def safe_load(text: str) -> Any:
    """Parse YAML safely (no Python objects, ever)."""
    return yaml.load(text, Loader=RecipeLoader)  # noqa: S506 (RecipeLoader is a SafeLoader)


@dataclass
class Recipe:
    """A resolved recipe: the merged data and, per key path, the file that set it."""

    data: dict[str, Any]
    path: Path | None = None
    origins: dict[str, str] = field(default_factory=dict)
    chain: list[Path] = field(default_factory=list)

    @property
    def name(self) -> str:
        return str(self.data.get("name") or (self.path.stem if self.path else "recipe"))

    def origin(self, keypath: str) -> str:
        """The file (or ``--set``) that gave ``keypath``, falling back to its nearest parent."""
        parts = keypath.split(".")
        while parts:
            key = ".".join(parts)
            if key in self.origins:
                return self.origins[key]
            parts.pop()
        return str(self.path) if self.path else "<recipe>"

    def to_yaml(self) -> str:
        return dump_yaml(self.data)


def dump_yaml(data: Mapping[str, Any]) -> str:
    return yaml.safe_dump(dict(data), sort_keys=False, default_flow_style=None, width=100)


def _swaps_component(old: Mapping[str, Any], new: Mapping[str, Any]) -> bool:
    """Does ``new`` choose another component than ``old`` (both ``{name: ...}`` configs)?"""
    return "name" in old and "name" in new and old["name"] != new["name"]


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Mappings merge recursively; anything else (lists included) is replaced.

    A component config whose ``name`` changes is replaced whole (the old component's settings
    would not fit the new one); a ``!delete`` value removes the key.
    """
    out = copy.deepcopy(dict(base))
    for key, value in override.items():
        if value is DELETE:
            out.pop(key, None)
        elif (
            isinstance(value, Mapping)
            and isinstance(out.get(key), Mapping)
            and not _swaps_component(out[key], value)
        ):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = _without_deletes(copy.deepcopy(value))
    return out


def _without_deletes(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_deletes(v) for k, v in value.items() if v is not DELETE}
    if isinstance(value, list):
        return [_without_deletes(v) for v in value if v is not DELETE]
    return value


def _leaf_paths(data: Any, prefix: str = "") -> Iterable[str]:
    if isinstance(data, Mapping) and data:
        for key, value in data.items():
            path = f"{prefix}.{key}" if prefix else str(key)
            yield path
            yield from _leaf_paths(value, path)


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise RecipeError(f"{path}: recipe file not found") from None
    except OSError as exc:
        raise RecipeError(f"{path}: cannot read recipe ({exc})") from exc
    try:
        data = safe_load(text)
    except yaml.YAMLError as exc:
        raise RecipeError(f"{path}: invalid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise RecipeError(f"{path}: a recipe must be a mapping, got {type(data).__name__}")
    return data


def _resolve_file(
    path: Path, stack: list[Path]
) -> tuple[dict[str, Any], dict[str, str], list[Path]]:
    path = path.resolve()
    if path in stack:
        cycle = " -> ".join(str(p) for p in [*stack[stack.index(path) :], path])
        raise RecipeError(f"recipe extends chain has a cycle: {cycle}")
    raw = _read_yaml(path)
    parents = raw.pop("extends", None)
    if parents is None:
        parents = []
    elif isinstance(parents, str):
        parents = [parents]
    elif not (isinstance(parents, list) and all(isinstance(p, str) for p in parents)):
        raise RecipeError(f"{path}: 'extends' must be a path or a list of paths")
    merged: dict[str, Any] = {}
    origins: dict[str, str] = {}
    chain: list[Path] = []
    for parent in parents:
        parent_path = (path.parent / parent)
        if not parent_path.exists():
            raise RecipeError(f"{path}: extends '{parent}', but {parent_path} does not exist")
        data, parent_origins, parent_chain = _resolve_file(parent_path, [*stack, path])
        merged = deep_merge(merged, data)
        origins.update(parent_origins)
        chain.extend(parent_chain)
    merged = deep_merge(merged, raw)
    raw = _without_deletes(raw)
    for leaf in _leaf_paths(raw):
        origins[leaf] = str(path)
    chain.append(path)
    return merged, origins, chain


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b.c=value`` -> (["a", "b", "c"], YAML-typed value)."""
    if "=" not in text:
        raise RecipeError(f"override '{text}' must look like key.path=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise RecipeError(f"override '{text}' has an empty key path")
    try:
        value = safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise RecipeError(f"override '{text}': value is not valid YAML ({exc})") from exc
    return key.split("."), value


def apply_override(data: dict[str, Any], parts: list[str], value: Any) -> None:
    """Set ``data[parts...] = value``, creating mappings; integer parts index lists."""
    node: Any = data
    for i, part in enumerate(parts[:-1]):
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            node = node[_list_index(node, part, where)]
            continue
        if not isinstance(node, dict):
            raise RecipeError(f"--set {'.'.join(parts)}: '{where}' is not a mapping")
        if not isinstance(node.get(part), (dict, list)):
            node[part] = {}
        node = node[part]
    last = parts[-1]
    if isinstance(node, list):
        idx = _list_index(node, last, ".".join(parts))
        if value is DELETE:
            del node[idx]
        else:
            node[idx] = _without_deletes(value)
    elif isinstance(node, dict):
        if value is DELETE:
            node.pop(last, None)
        elif last == "name" and "name" in node and node["name"] != value:
            node.clear()  # another component: the old one's settings do not apply
            node["name"] = value
        else:
            node[last] = _without_deletes(value)
    else:
        raise RecipeError(f"--set {'.'.join(parts)}: parent is not a mapping")


def _list_index(node: list[Any], part: str, where: str) -> int:
    try:
        idx = int(part)
    except ValueError:
        raise RecipeError(f"--set: '{where}' indexes a list; use a number") from None
    if not -len(node) <= idx < len(node):
        raise RecipeError(f"--set: '{where}' is out of range (list of {len(node)})")
    return idx


def load_recipe(path: str | Path, overrides: Iterable[str] = ()) -> Recipe:
    """Read a recipe file, resolve its ``extends`` chain and apply ``--set`` overrides."""
    path = Path(path)
    data, origins, chain = _resolve_file(path, [])
    for text in overrides:
        parts, value = parse_override(text)
        apply_override(data, parts, value)
        origins[".".join(parts)] = OVERRIDE_ORIGIN
        for leaf in _leaf_paths(value, ".".join(parts)):
            origins[leaf] = OVERRIDE_ORIGIN
    return Recipe(data=data, path=path.resolve(), origins=origins, chain=chain)


def recipe_from_dict(data: Mapping[str, Any], overrides: Iterable[str] = ()) -> Recipe:
    """A recipe built in code (notebooks, tests, checkpoints)."""
    out = copy.deepcopy(dict(data))
    origins: dict[str, str] = {leaf: "<dict>" for leaf in _leaf_paths(out)}
    for text in overrides:
        parts, value = parse_override(text)
        apply_override(out, parts, value)
        origins[".".join(parts)] = OVERRIDE_ORIGIN
    return Recipe(data=out, origins=origins)


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested mappings (and lists) to dotted keys: ``{"a": {"b": 1}} -> {"a.b": 1}``."""
    out: dict[str, Any] = {}
    if isinstance(data, Mapping):
        if not data and prefix:
            out[prefix] = {}
        for key, value in data.items():
            out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    elif isinstance(data, list) and data and any(isinstance(v, (Mapping, list)) for v in data):
        for i, value in enumerate(data):
            out.update(flatten(value, f"{prefix}.{i}"))
    else:
        out[prefix] = data
    return out
