"""``mpr study SUITE``: recipes x seeds x query conditions, trained, evaluated and tabulated.

A suite is a YAML file (or the name of a bundled one, ``mpr/suites/<name>.yaml``; see
``docs/study.md``). Every (recipe, seed) is trained once (a model without trainable parameters
is evaluated as built) and evaluated once under all of the suite's conditions; every run goes
to one MLflow experiment named after the suite, tagged with the suite, the recipe label and
the seed. The output folder gets ``results.csv`` (one row per recipe x seed x condition x split
x metric), Markdown tables and PNG figures (``mpr.study_report``), and ``state.json``, which
makes an interrupted suite continue where it stopped.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import MprError
from .registry import Registries
from .spec import RunSpec

SUITES_DIR = Path(__file__).resolve().parent / "suites"
SUFFIX = ".yaml"
STATE_FILE = "state.json"
RESULTS_FILE = "results.csv"
TABLES = ("ablation", "modality", "fog", "rotation", "methods")
CONDITION_KINDS = ("clear", "fog", "rain", "snow", "rotate")
SUITE_KEYS = ("name", "description", "recipes", "seeds", "conditions", "set", "tables",
              "synthesize")
RECIPE_KEYS = ("recipe", "label", "row", "group", "set", "untrained")
#: Weather settings a bare ``rain`` / ``snow`` condition gets (the plugin's default rate is 0).
DEFAULT_WEATHER: dict[str, dict[str, Any]] = {
    "fog": {"visibility": 50.0},
    "rain": {"rate": 10.0},  # mm/h: heavy rain
    "snow": {"rate": 1.0},  # mm/h of melted water: heavy snowfall
}

Log = Callable[[str], None]


class SuiteError(MprError):
    """A study suite file is missing or invalid."""


@dataclass(frozen=True)
class Condition:
    """One query condition: clear, a weather model, or a rotation (degrees)."""

    key: str  # column of results.csv: clear, fog200, rain, snow, rot60
    kind: str  # clear | fog | rain | snow | rotate
    level: float | None = None  # fog visibility (m) or rotation angle (deg)
    weather: Mapping[str, Any] | None = None  # the augmentation config

    @property
    def label(self) -> str:
        if self.kind == "fog" and self.level is not None:
            return f"fog {self.level:g} m"
        if self.kind == "rotate":
            return f"rot {self.level:g} deg"
        if self.weather is not None:
            extra = ", ".join(f"{k}={v}" for k, v in self.weather.items() if k != "name")
            return f"{self.kind} ({extra})" if extra else self.kind
        return self.kind


@dataclass(frozen=True)
class SuiteRecipe:
    """One recipe of a suite: its file or name, a unique label, its table row, overrides.

    ``untrained`` rows evaluate the model as built (random weights from the seed): the
    baseline a trained model must beat by a wide margin to count as not collapsed.
    """

    recipe: str
    label: str
    row: str
    values: Mapping[str, Any] = field(default_factory=dict)
    untrained: bool = False


@dataclass(frozen=True)
class Suite:
    name: str
    path: Path | None
    recipes: tuple[SuiteRecipe, ...]
    seeds: tuple[int, ...]
    conditions: tuple[Condition, ...]
    values: Mapping[str, Any] = field(default_factory=dict)
    tables: tuple[str, ...] = TABLES
    synthesize: Mapping[str, Any] | None = None
    description: str = ""


# ---- reading a suite -----------------------------------------------------------------------


def suite_names() -> list[str]:
    """The bundled suites' names."""
    return sorted(p.stem for p in SUITES_DIR.glob(f"*{SUFFIX}"))


def resolve_suite(argument: str | Path) -> Path:
    """A suite file: ``argument`` if it is one, else a bundled suite of that name."""
    path = Path(argument)
    if path.is_file():
        return path
    text = str(argument)
    bundled = SUITES_DIR / (text if text.endswith(SUFFIX) else text + SUFFIX)
    if "/" not in text and bundled.is_file():
        return bundled
    raise SuiteError(
        f"{text}: no suite file of that name, and no bundled suite called that "
        f"(bundled: {', '.join(suite_names()) or 'none'})"
    )


def load_suite(argument: str | Path) -> Suite:
    """Read and check a suite file (or bundled suite name)."""
    from .recipe import safe_load

    path = resolve_suite(argument)
    try:
        data = safe_load(path.read_text(encoding="utf-8"), str(path))
    except OSError as exc:
        raise SuiteError(f"{path}: cannot read the suite ({exc.strerror or exc})") from exc
    return parse_suite(data, path)


def _fail(where: str, message: str) -> SuiteError:
    return SuiteError(f"{where}: {message}")


def _mapping(value: Any, where: str, key: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise _fail(where, f"'{key}' must be a mapping of key paths to values "
                           f"(e.g. {{train.epochs: 8}}), not {type(value).__name__}")
    return {str(k): v for k, v in value.items()}


def parse_suite(data: Any, path: Path | None = None) -> Suite:
    """A suite from its YAML data; every problem names the key and the valid values."""
    where = str(path) if path else "<suite>"
    if not isinstance(data, Mapping):
        raise _fail(where, f"a suite is a mapping with the keys {', '.join(SUITE_KEYS)}")
    unknown = [k for k in data if k not in SUITE_KEYS]
    if unknown:
        raise _fail(where, f"unknown key '{unknown[0]}' (valid: {', '.join(SUITE_KEYS)})")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise _fail(where, "'name' (the MLflow experiment of every run) must be a non-empty "
                           "string")
    recipes = _recipes(data.get("recipes"), where)
    seeds = data.get("seeds", [0])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds)):
        raise _fail(where, f"'seeds' must be a non-empty list of integers, not {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise _fail(where, f"'seeds' lists a seed twice: {seeds}")
    tables = data.get("tables", list(TABLES))
    if not isinstance(tables, list) or not all(isinstance(t, str) for t in tables):
        raise _fail(where, f"'tables' must be a list of table names (valid: {', '.join(TABLES)})")
    bad = [t for t in tables if t not in TABLES]
    if bad:
        raise _fail(where, f"tables: unknown table '{bad[0]}' (valid: {', '.join(TABLES)})")
    synthesize = data.get("synthesize")
    if synthesize is not None and not isinstance(synthesize, Mapping):
        raise _fail(where, "'synthesize' must be a mapping, e.g. {preset: quickstart, seed: 0}")
    return Suite(
        name=name.strip(),
        path=path,
        recipes=recipes,
        seeds=tuple(seeds),
        conditions=parse_conditions(data.get("conditions", ["clear"]), where),
        values=_mapping(data.get("set"), where, "set"),
        tables=tuple(tables),
        synthesize=dict(synthesize) if synthesize else None,
        description=str(data.get("description") or ""),
    )


def _recipes(value: Any, where: str) -> tuple[SuiteRecipe, ...]:
    if not isinstance(value, list) or not value:
        raise _fail(where, "'recipes' must be a non-empty list of recipe names or files, or "
                           "mappings {recipe: NAME, label: ..., row: ..., set: {...}}")
    out: list[SuiteRecipe] = []
    for i, item in enumerate(value):
        at = f"recipes[{i}]"
        if isinstance(item, str):
            item = {"recipe": item}
        if not isinstance(item, Mapping) or not isinstance(item.get("recipe"), str):
            raise _fail(where, f"{at}: give a recipe name or file, or a mapping with a "
                               f"'recipe' key (keys: {', '.join(RECIPE_KEYS)})")
        unknown = [k for k in item if k not in RECIPE_KEYS]
        if unknown:
            raise _fail(where, f"{at}: unknown key '{unknown[0]}' "
                               f"(valid: {', '.join(RECIPE_KEYS)})")
        recipe = str(item["recipe"])
        label = str(item.get("label") or Path(recipe).with_suffix("").name)
        row = str(item.get("row") or item.get("group") or label)
        untrained = item.get("untrained", False)
        if not isinstance(untrained, bool):
            raise _fail(where, f"{at}.untrained must be true or false, not {untrained!r}")
        out.append(SuiteRecipe(recipe, label, row, _mapping(item.get("set"), where, f"{at}.set"),
                               untrained))
    labels = [r.label for r in out]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:
        raise _fail(where, f"recipes: the label '{twice[0]}' is used twice; give each recipe "
                           "its own 'label'")
    return tuple(out)


def _number(value: Any, where: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise _fail(where, f"{what} must be a number, not {value!r}")
    return float(value)


def _check_number(value: Any, where: str, what: str) -> int | float:
    """``value`` itself once it is a finite number (50 stays 50: it names the metrics)."""
    _number(value, where, what)
    return value  # type: ignore[no-any-return]


def parse_conditions(value: Any, where: str = "<suite>") -> tuple[Condition, ...]:
    """``[clear, {fog: [200, 50]}, rain, {snow: {rate: 2}}, {rotate: [0, 60]}]``."""
    if not isinstance(value, list) or not value:
        raise _fail(where, f"'conditions' must be a non-empty list of {', '.join(CONDITION_KINDS)}"
                           " (e.g. [clear, {fog: [200, 50]}, rain, {rotate: [0, 90]}])")
    out: list[Condition] = []
    for i, item in enumerate(value):
        at = f"conditions[{i}]"
        if isinstance(item, str):
            kind, setting = item, None
        elif isinstance(item, Mapping) and len(item) == 1:
            kind, setting = next(iter(item.items()))
        else:
            raise _fail(where, f"{at}: give a condition name or a one-key mapping "
                               f"(valid names: {', '.join(CONDITION_KINDS)})")
        if kind not in CONDITION_KINDS:
            raise _fail(where, f"{at}: unknown condition '{kind}' "
                               f"(valid: {', '.join(CONDITION_KINDS)})")
        out += _expand(str(kind), setting, where, at)
    keys = [c.key for c in out]
    twice = sorted({k for k in keys if keys.count(k) > 1})
    if twice:
        raise _fail(where, f"conditions: '{twice[0]}' is listed twice")
    return tuple(out)


def _expand(kind: str, setting: Any, where: str, at: str) -> list[Condition]:
    if kind == "clear":
        if setting not in (None, True):
            raise _fail(where, f"{at}: 'clear' takes no settings")
        return [Condition("clear", "clear")]
    if kind == "rotate":
        angles = setting if isinstance(setting, list) else None
        if not angles:
            raise _fail(where, f"{at}: rotate needs a list of angles in degrees, e.g. "
                               "{rotate: [0, 60, 120, 180, 240, 300]}")
        return [Condition(f"rot{_number(a, where, f'{at}.rotate'):g}", "rotate",
                          float(a)) for a in angles]
    if kind == "fog" and isinstance(setting, list):
        if not setting:
            raise _fail(where, f"{at}: fog needs visibilities in metres, e.g. {{fog: [200, 50]}}")
        return [_weather("fog", {"visibility": _check_number(v, where, f"{at}.fog")})
                for v in setting]
    if setting is None:
        return [_weather(kind, dict(DEFAULT_WEATHER[kind]), bare=True)]
    if not isinstance(setting, Mapping):
        raise _fail(where, f"{at}: {kind} takes a mapping of the weather model's settings "
                           f"(e.g. {{{kind}: {DEFAULT_WEATHER[kind]}}})"
                    + (" or a list of visibilities" if kind == "fog" else ""))
    return [_weather(kind, {**DEFAULT_WEATHER[kind], **dict(setting)})]


def _weather(kind: str, settings: dict[str, Any], bare: bool = False) -> Condition:
    from .evaluation.variants import variant_key

    config = {"name": kind, **settings}
    if kind == "fog" and set(settings) == {"visibility"}:
        level = float(settings["visibility"])
        return Condition(f"fog{level:g}", "fog", level, config)
    key = kind if bare else variant_key(config)
    level = settings.get("visibility") if kind == "fog" else None
    return Condition(key, kind, None if level is None else float(level), config)


# ---- the state file ------------------------------------------------------------------------


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True), encoding="utf-8")
    os.replace(tmp, path)


@dataclass
class StudyState:
    """What an output folder has done: trainings (with checkpoints) and evaluations (rows)."""

    path: Path
    suite: str
    trainings: dict[str, dict[str, Any]] = field(default_factory=dict)
    evaluations: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: run key -> the training in progress: start time, training fingerprint and, once
    #: interrupted, the checkpoint it saved (a bare start time in older state files)
    started: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def open(cls, folder: Path, suite: str) -> StudyState:
        path = folder / STATE_FILE
        if not path.exists():
            return cls(path, suite)
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SuiteError(f"{path}: not a readable study state ({exc}); move it away to "
                             "start the suite afresh") from exc
        if doc.get("suite") != suite:
            raise SuiteError(f"{path}: this folder holds the study '{doc.get('suite')}', not "
                             f"'{suite}'; choose another --output")
        return cls(path, suite, dict(doc.get("trainings", {})),
                   dict(doc.get("evaluations", {})), dict(doc.get("started", {})))

    def save(self) -> None:
        _write_json(self.path, {"suite": self.suite, "trainings": self.trainings,
                                "evaluations": self.evaluations, "started": self.started})

    def rows(self, order: Sequence[str]) -> list[dict[str, Any]]:
        """The rows of the evaluations of the run keys ``order`` (the suite's plan), in that
        order, so that tables list the recipes as the suite does, resumed or not. A row or
        seed taken out of the suite leaves the tables; its evaluation stays in the state
        and is used again if it comes back unchanged."""
        return [row for k in order if k in self.evaluations
                for row in self.evaluations[k]["rows"]]


# ---- running -------------------------------------------------------------------------------


def suite_argument(suite: Suite) -> str:
    """The SUITE argument of ``mpr study`` that names ``suite``: a bundled suite's name, else
    its file."""
    if suite.path is None:
        return suite.name
    path = Path(suite.path)
    return path.stem if path.resolve().parent == SUITES_DIR else str(path)


def study_plan(suite: Suite) -> list[tuple[SuiteRecipe, int]]:
    """The (recipe, seed) runs in order, seed by seed: a study stopped part-way has every row
    of the suite for its first seeds."""
    return [(item, seed) for seed in suite.seeds for item in suite.recipes]


def run_key(label: str, seed: int) -> str:
    return f"{label}/seed{seed}"


def _digest(data: Any) -> str:
    text = json.dumps(data, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


#: Settings added after studies had recorded fingerprints, with their defaults: a fingerprint
#: leaves them out at the default, so the finished runs of those studies still match.
LATE_DEFAULTS: dict[tuple[str, ...], Any] = {
    ("branches", "*", "weight"): 1.0,
    ("branches", "*", "gate"): None,
    ("eval", "database_rotations"): [],
    ("init",): "global",
    ("train", "init_from"): {"checkpoint": "", "modules": []},
}


def _drop_late_defaults(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (a full recipe mapping) without the :data:`LATE_DEFAULTS` at their default."""
    for path, default in LATE_DEFAULTS.items():
        parents = [data]
        for key in path[:-1]:
            parents = [child for p in parents
                       for child in (p.values() if key == "*" else [p.get(key)])
                       if isinstance(child, dict)]
        for parent in parents:
            if path[-1] in parent and parent[path[-1]] == default:
                del parent[path[-1]]
    return data


def fingerprint(spec: RunSpec) -> str:
    """A hash of the resolved recipe: a changed recipe is trained again."""
    return _digest(_drop_late_defaults(spec.to_mapping(full=True)))


def training_fingerprint(spec: RunSpec) -> str:
    """A hash of what training reads: the resolved recipe without its name, tracking, test
    splits, branch weights and gates (retrieval settings) and evaluation settings other than
    the inference batch (mining uses it). Rows with equal ones share one training."""
    data = _drop_late_defaults(spec.to_mapping(full=True))
    for key in ("name", "tracking"):
        data.pop(key, None)
    data["eval"] = {"batch_size": spec.eval.batch_size}
    data.get("data", {}).pop("test", None)
    for branch in data.get("branches", {}).values():
        branch.pop("weight", None)
        branch.pop("gate", None)
    return _digest(data)


def row_complete(key: str, state: StudyState, digest: str, conditions: Sequence[str]) -> bool:
    """Has ``state`` this row's training (for fingerprint ``digest``, its checkpoint still
    there) and its evaluation under ``conditions``? Such a row is skipped."""
    trained, evaluated = state.trainings.get(key), state.evaluations.get(key)
    if not trained or not evaluated or trained.get("fingerprint") != digest:
        return False
    checkpoint = trained.get("checkpoint")
    return evaluated.get("conditions") == list(conditions) and (
        not checkpoint or Path(checkpoint).exists())


def _twin_training(key: str, digests: Mapping[str, str], trains_as: Mapping[str, str],
                   state: StudyState) -> str | None:
    """Another row's finished training that this row's training would repeat, if any
    (``digests`` and ``trains_as``: every suite row's fingerprint and training fingerprint)."""
    for other, done in state.trainings.items():
        if (other == key or other not in digests or not done.get("trained")
                or done.get("reused_from") or done.get("fingerprint") != digests[other]
                or not Path(done.get("checkpoint") or "").is_file()):
            continue
        if trains_as[other] == trains_as[key]:
            return other
    return None


def _prepared_as(spec: RunSpec) -> str:
    """What preparing ``spec``'s cache depends on: its datasets, cache and representations
    (recipes equal in these are prepared once)."""
    data = spec.to_mapping(full=True)
    reps = {name: sensor["representation"] for name, sensor in data["sensors"].items()
            if name in spec.used_sensors}
    return _digest({"data": data["data"], "representations": reps})


def modality(spec: RunSpec) -> str:
    """L, R or LR from the dataset sensors the model reads."""
    sources = [spec.source_of(s).lower() for s in spec.used_sensors]
    lidar = any("lidar" in s or "velodyne" in s or "ouster" in s for s in sources)
    radar = any("radar" in s for s in sources)
    return ("L" if lidar else "") + ("R" if radar else "") or "-"


def study_spec(suite: Suite, item: SuiteRecipe, seed: int, registries: Registries) -> RunSpec:
    """The recipe with the suite's and the item's overrides, the seed and the experiment."""
    from .validate import load_spec, with_values

    spec = load_spec(item.recipe, [], registries)
    values = {**suite.values, **item.values, "seed": seed, "tracking.experiment": suite.name,
              "eval.query_augmentations": [], "eval.rotate": []}
    return with_values(spec, values)


def _trainable(spec: RunSpec) -> bool:
    from .model import build_model
    from .training.trainer import trainable_parameters

    return trainable_parameters(build_model(spec)) > 0


def _tag(spec: RunSpec, run_id: str | None, tags: Mapping[str, str]) -> None:
    if not run_id or not spec.tracking.enabled:
        return
    from .tracking import get_client, resolve_uri

    client = get_client(resolve_uri(spec.to_mapping()))
    for key, value in tags.items():
        client.set_tag(run_id, key, value)


def condition_rows(report: Any, conditions: Sequence[Condition]) -> dict[tuple[str, str], dict]:
    """{(condition key, split): metrics} from an evaluation of all conditions at once."""
    out: dict[tuple[str, str], dict[str, float]] = {}
    rotations = [c for c in conditions if c.kind == "rotate"]
    for result in report.results:
        if not result.primary_precision:
            continue
        variant = result.variant
        if variant.clear:
            matched = [c for c in conditions if c.kind == "clear"]
            matched += [c for c in rotations if (c.level or 0.0) % 360.0 == 0.0]
        elif variant.augmentations:
            matched = [c for c in conditions if c.weather is not None
                       and [dict(c.weather)] == [dict(a) for a in variant.augmentations]]
        else:
            degrees = math.degrees(variant.angle)
            matched = [min(rotations, key=lambda c: abs(((c.level or 0.0) - degrees + 180.0)
                                                       % 360.0 - 180.0))] if rotations else []
        for condition in matched:
            out[(condition.key, result.split)] = result.metric_dict()
    return out


def _eval_rows(suite: Suite, item: SuiteRecipe, spec: RunSpec, seed: int, run_id: str | None,
               report: Any) -> list[dict[str, Any]]:
    rows = []
    found = condition_rows(report, suite.conditions)
    for condition in suite.conditions:
        for split in report.splits:
            metrics = found.get((condition.key, split))
            if metrics is None:
                raise MprError(f"{item.label} seed {seed}: the evaluation gave no result for "
                               f"condition '{condition.key}' on split '{split}'")
            for metric, value in metrics.items():
                rows.append({
                    "suite": suite.name, "recipe": item.label, "row": item.row,
                    "modality": modality(spec), "seed": seed, "condition": condition.key,
                    "kind": condition.kind,
                    "level": "" if condition.level is None else condition.level,
                    "split": split, "metric": metric, "value": float(value),
                    "run_id": run_id or "",
                })
    return rows


def _weather_arguments(suite: Suite) -> tuple[list[float], list[dict[str, Any]]]:
    rotate = [float(c.level or 0.0) for c in suite.conditions if c.kind == "rotate"]
    weather = [dict(c.weather) for c in suite.conditions if c.weather is not None]
    return rotate, weather


def _default_train(spec: RunSpec, quiet: bool, resume: str | None = None) -> Any:
    from .training import train

    return train(spec, resume=resume, quiet=quiet)


def _default_evaluate(spec: RunSpec, **kw: Any) -> Any:
    from .evaluation import evaluate

    return evaluate(spec, **kw)


@dataclass
class StudyResult:
    output: Path
    rows: list[dict[str, Any]]
    trained: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    tracking_uri: str = ""


def run_study(
    suite: Suite,
    output: Path,
    *,
    registries: Registries,
    quiet: bool = False,
    log: Log = print,
    train_fn: Callable[..., Any] = _default_train,
    evaluate_fn: Callable[..., Any] = _default_evaluate,
    prepare: Callable[[RunSpec], None] | None = None,
    eval_progress: Callable[[], contextlib.AbstractContextManager[Any]] | None = None,
    jobs: int = 1,
    threads: int | None = None,
    render_tables: bool = True,
) -> StudyResult:
    """Train and evaluate every (recipe, seed) of ``suite`` not yet done in ``output``.

    ``jobs`` > 1 runs the suite's parts (a seed's rows that share one training, or one
    untrained row) in that many worker processes of ``threads`` threads each
    (``mpr.study_jobs``), which train and evaluate as the defaults of ``train_fn`` and
    ``evaluate_fn`` do. ``train_fn(spec, quiet)`` trains a row; it is called as
    ``train_fn(spec, quiet, checkpoint)`` to go on with a training that was interrupted."""
    from .evaluation.descriptor_memo import shared_descriptors
    from .study_report import render, write_csv
    from .tracking import resolve_uri
    from .view_store import VIEWS_DIR
    from .views import shared_views

    output.mkdir(parents=True, exist_ok=True)
    state = StudyState.open(output, suite.name)
    plan = study_plan(suite)
    specs = {run_key(i.label, s): study_spec(suite, i, s, registries) for i, s in plan}
    order = list(specs)  # the plan's run keys, in order
    digests = {k: fingerprint(s) for k, s in specs.items()}
    trains_as = {k: training_fingerprint(s) for k, s in specs.items()}
    _synthesize(suite, specs.values(), registries, log)
    prepared: set[str] = set()
    result = StudyResult(output, [])
    rotate, weather = _weather_arguments(suite)
    condition_keys = [c.key for c in suite.conditions]
    total = len(plan)
    serial = plan
    if jobs > 1:
        from .study_jobs import run_parts

        if train_fn is not _default_train or evaluate_fn is not _default_evaluate:
            raise MprError("a study with jobs > 1 trains and evaluates in worker processes; "
                           "train_fn and evaluate_fn work with jobs=1 only")
        if prepare is not None:
            for spec in {_prepared_as(s): s for s in specs.values()}.values():
                prepare(spec)
        result.trained, result.skipped = run_parts(
            suite, output, state, specs, digests, trains_as, condition_keys, jobs=jobs,
            threads=threads, quiet=quiet, log=log)
        serial = []  # every row was run by a worker
    # the recipes of one seed that read the same representations render each weather
    # query once; the rows of one training compute each descriptor once
    with shared_views(folder=output / VIEWS_DIR), shared_descriptors():
        for n, (item, seed) in enumerate(serial, 1):
            key = run_key(item.label, seed)
            spec = specs[key]
            step = f"[{n}/{total}] {item.label} seed {seed}"
            digest = digests[key]
            tags = {"mpr.study.suite": suite.name, "mpr.study.recipe": item.label,
                    "mpr.study.seed": str(seed)}
            if row_complete(key, state, digest, condition_keys):
                log(f"{step}: trained and evaluated before; skipping it")
                result.skipped.append(key)
                continue
            done = state.trainings.get(key)
            if done and done.get("fingerprint") != digest:
                state.evaluations.pop(key, None)
                if done.get("training_fingerprint") == trains_as[key]:
                    log(f"{step}: only settings that training ignores changed; evaluating the "
                        "trained model again")
                    done = {**done, "fingerprint": digest}
                    state.trainings[key] = done
                else:
                    log(f"{step}: the recipe changed since it was trained; training it again")
                    done = None
            if done and done.get("checkpoint") and not Path(done["checkpoint"]).exists():
                log(f"{step}: checkpoint {done['checkpoint']} is gone; training again")
                state.evaluations.pop(key, None)
                done = None
            if prepare is not None:
                prepared_as = _prepared_as(spec)
                if prepared_as not in prepared:
                    prepare(spec)
                    prepared.add(prepared_as)
            twin = None if done or item.untrained else _twin_training(key, digests, trains_as,
                                                                       state)
            if twin is not None:
                log(f"{step}: trains as {twin.replace('/seed', ' seed ')} did (only settings "
                    "that training ignores differ); evaluating its checkpoint")
                done = {**state.trainings[twin], "reused_from": twin}
                state.trainings[key] = {**done, "fingerprint": digest,
                                        "training_fingerprint": trains_as[key]}
                state.save()
            if done is None:
                done = _train_one(spec, step, key, state, train_fn, quiet, log, item.untrained,
                                  trains_as[key])
                state.trainings[key] = {**done, "fingerprint": digest,
                                        "training_fingerprint": trains_as[key]}
                state.started.pop(key, None)
                state.save()
                if done["trained"]:
                    result.trained.append(key)
                _tag(spec, done.get("run_id"), tags)
            elif not done.get("reused_from"):
                log(f"{step}: trained before ({done['checkpoint']}); skipping training"
                    if done.get("checkpoint") else f"{step}: not trainable; evaluating it as built")
            start = time.monotonic()
            log(f"{step}: evaluating under {len(condition_keys)} conditions "
                   f"({', '.join(condition_keys)})")
            kw: dict[str, Any] = {"rotate": rotate, "weather": weather}
            # a shared training's run keeps its own row's metrics: this row gets an eval run
            own_run = None if done.get("reused_from") else done.get("run_id")
            if done.get("checkpoint"):
                kw.update(checkpoint=done["checkpoint"], run_id=own_run)
            with (eval_progress() if eval_progress else contextlib.nullcontext(None)) as bars:
                report = evaluate_fn(spec, progress=bars, **kw)
            for note in report.notes:
                log(f"{step}: note: {note}")
            run_id = own_run or report.run_id
            if not own_run:
                _tag(spec, report.run_id, tags)
            rows = _eval_rows(suite, item, spec, seed, run_id, report)
            state.evaluations[key] = {"conditions": condition_keys, "run_id": run_id, "rows": rows}
            state.save()
            write_csv(output / RESULTS_FILE, state.rows(order))
            ar1 = next((r["value"] for r in rows if r["metric"] == "ar1"), float("nan"))
            log(f"{step}: evaluated in {time.monotonic() - start:.0f} s "
                   f"(clear AR@1 {ar1:.2f} on {report.splits[0]})")
    result.rows = state.rows(order)
    write_csv(output / RESULTS_FILE, result.rows)
    result.files = [output / RESULTS_FILE]
    if render_tables:
        result.files += render(result.rows, output, suite.tables, suite.name,
                               suite_argument(suite))
    result.tracking_uri = resolve_uri(next(iter(specs.values())).to_mapping())
    return result


def _stopped_checkpoint(started: Any, training_digest: str) -> str | None:
    """The checkpoint an interrupted training of this row saved, when it is still there and
    was trained with the same settings (``state.started`` entries of older studies are bare
    start times)."""
    if not isinstance(started, dict) or started.get("training_fingerprint") != training_digest:
        return None
    checkpoint = started.get("checkpoint")
    return checkpoint if checkpoint and Path(checkpoint).is_file() else None


def _train_one(spec: RunSpec, step: str, key: str, state: StudyState,
               train_fn: Callable[..., Any], quiet: bool, log: Log,
               untrained: bool, training_digest: str) -> dict:
    """Train one row, going on from the checkpoint of an interrupted training of it (the
    trainer resumes exactly where it stopped); an interrupt records that checkpoint."""
    from .training.interrupt import TrainingInterrupted
    from .training.trainer import NothingToTrain

    if untrained:
        log(f"{step}: untrained row; evaluating the model as built")
        return {"trained": False, "checkpoint": None, "run_id": None}
    resume = _stopped_checkpoint(state.started.get(key), training_digest)
    if resume:
        log(f"{step}: going on with the training interrupted before ({resume})")
    elif key in state.started:
        log(f"{step}: the training started before did not finish; training from the start")
    if not _trainable(spec):
        log(f"{step}: the model has no trainable parameters; evaluating it as built")
        return {"trained": False, "checkpoint": None, "run_id": None}
    state.started[key] = {"at": time.time(), "training_fingerprint": training_digest}
    state.save()
    start = time.monotonic()
    log(f"{step}: training ({spec.train.epochs} epochs)")
    try:
        trained = train_fn(spec, quiet, resume) if resume else train_fn(spec, quiet)
    except NothingToTrain:
        log(f"{step}: nothing to train; evaluating the model as built")
        return {"trained": False, "checkpoint": None, "run_id": None}
    except TrainingInterrupted as stopped:
        if stopped.checkpoint:
            state.started[key] = {**state.started[key],
                                  "checkpoint": str(Path(stopped.checkpoint).resolve())}
            state.save()
        raise
    log(f"{step}: trained in {time.monotonic() - start:.0f} s: {trained.checkpoint}")
    return {"trained": True, "checkpoint": str(Path(trained.checkpoint).resolve()),
            "run_id": trained.run_id}


def _synthesize(suite: Suite, specs: Any, registries: Registries, log: Log) -> None:
    """Write the synthetic dataset the suite names (``synthesize:``) where it is missing."""
    if not suite.synthesize:
        return
    from .quickstart import data_root, ensure_dataset

    settings = dict(suite.synthesize)
    roots = {data_root(s) for s in specs if s.data.train is not None and "root" in s.data.train}
    for root in sorted(roots):
        written = ensure_dataset(
            root, int(settings.get("seed", 0)), registries,
            synthesizer=str(settings.get("synthesizer", "simworld")),
            preset=str(settings.get("preset", "quickstart")),
            fmt=str(settings.get("format", "mulran")),
        )
        log(f"synthesized {root}" if written else f"using the dataset in {root}")
