"""Resuming a training run: find its checkpoint, check what it holds, and decide the run spec.

The checkpoint's embedded recipe is checked like any recipe (``mpr.validate.build_spec``) and
decides the run; a recipe given beside ``--resume`` may only change ``train.epochs`` (to train
longer) and ``train.workers`` (which does not change results). Where the run logs and writes
is the original run's: its run directory (where the checkpoint lies) and the tracking store it
was started in, never the current environment's.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..checkpoint import load_checkpoint, resolve_checkpoint
from ..errors import TrainingError
from ..recipe import Recipe, flatten
from ..registry import Registries
from ..spec import RunSpec
from ..validate import build_spec, with_values

#: The settings a resumed run may change.
RESUMABLE_KEYS = ("train.epochs", "train.workers")
#: Checkpoint entry holding the tracking URI the run was started with.
TRACKING_URI_KEY = "tracking_uri"
DEFAULT_OUTPUT = "runs"


@dataclass
class ResumePoint:
    """A run to go on with: its spec, checkpoint document, checkpoint file and directory."""

    spec: RunSpec
    doc: dict[str, Any]
    checkpoint: Path
    run_id: str

    @property
    def run_dir(self) -> Path:
        """The run's directory (``<run dir>/checkpoints/<file>``)."""
        return self.checkpoint.parent.parent

    @property
    def tracking_uri(self) -> str | None:
        """The tracking store of the original run (None for checkpoints that lack it)."""
        uri = self.doc.get(TRACKING_URI_KEY)
        return str(uri) if isinstance(uri, str) and uri else None


def stable_uri(uri: str) -> str:
    """A tracking URI that means the same store from any working directory (a relative
    sqlite path made absolute)."""
    prefix = "sqlite:///"
    if uri.startswith(prefix) and not uri.startswith(prefix + "/"):
        return prefix + str(Path(uri[len(prefix):]).resolve())
    return uri


def recipe_changes(stored: RunSpec, given: RunSpec) -> list[str]:
    """Key paths whose values differ between two specs (defaults spelled out), besides the
    ones a resumed run may change."""
    a, b = flatten(stored.to_mapping(full=True)), flatten(given.to_mapping(full=True))
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and k not in RESUMABLE_KEYS)


def resume_point(
    target: str | Path,
    given: RunSpec | None,
    registries: Registries,
    notify: Callable[[str], None] | None = None,
) -> ResumePoint:
    """The run ``target`` (a run id, run directory or checkpoint) names, checked.

    Raises ``TrainingError`` for a model-only checkpoint, a recipe that differs from the
    checkpoint's, and ``RecipeError`` (naming the checkpoint) when its recipe has problems.
    """
    output = given.train.output if given is not None else DEFAULT_OUTPUT
    path = resolve_checkpoint(target, output or DEFAULT_OUTPUT, notify)
    doc = load_checkpoint(path)
    if "run_id" not in doc or "optimizer" not in doc:
        raise TrainingError(f"{target}: a model-only checkpoint cannot resume training")
    stored = doc["recipe"]
    if not isinstance(stored, Mapping):
        raise TrainingError(f"{path}: the checkpoint's recipe is not a mapping")
    recipe = Recipe(data=copy.deepcopy(dict(stored)), origins={str(k): str(path) for k in stored})
    spec = build_spec(recipe, registries, where=f"{path} (the checkpoint's recipe)")
    if given is not None:
        changed = recipe_changes(spec, given)
        if changed:
            raise TrainingError(
                f"--resume: the recipe differs from the checkpoint's at {', '.join(changed)}; "
                "only train.epochs may change when resuming (and train.workers, which does "
                "not change results)"
            )
        kept = {k: getattr(given.train, k.split(".")[1]) for k in RESUMABLE_KEYS if given.gives(k)}
        if kept:
            spec = with_values(spec, kept)
    return ResumePoint(spec, doc, path, str(doc["run_id"]))
