"""The Python API for using a model: ``mpr.load`` and ``mpr.PlaceDatabase``.

::

    import mpr
    model = mpr.load("runs/quickstart/<run id>/checkpoints/last.pt")   # or a recipe, an
    descriptor = model.describe(frame)                                  # MLflow model URI
    db = mpr.PlaceDatabase(model, index="flat")
    db.add(frame)                        # pose, stamp and id from the frame
    matches = db.query(other_frame, k=5, exclude_recent_s=30)

``mpr.load`` takes an mpr checkpoint (``.pt``), a run folder holding ``checkpoints/last.pt``, a
recipe (file or name: its freshly initialised model, which is all a parameter-free method such
as Scan Context needs) or an MLflow model (``runs:/<run id>/model``, ``models:/<name>/<version>``
or a downloaded model folder) logged by :func:`mpr.mlflow_model.log_trained_model`.

A :class:`PlaceModel` renders raw sensor data through the recipe's representations (in
Python/numpy) and runs the network on the rendered images; ``describe`` returns the model's
final descriptor (float32, every branch part L2-normalised). The surface documented in
``docs/api.md`` is stable; everything else in mpr may change between versions.
"""

from __future__ import annotations

import re
import shutil
import tempfile
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MprError
from .frames import Frame, PointCloud, PolarScan, Pose2D, SensorData
from .placedb import Match, PlaceDatabase, ScoreCalibration

if TYPE_CHECKING:  # pragma: no cover
    import torch

    from .registry import Registries
    from .spec import RunSpec

__all__ = ["Match", "PlaceDatabase", "PlaceModel", "ScoreCalibration", "SensorInput", "load"]

#: A URI MLflow resolves (``runs:/``, ``models:/``, ``mlflow-artifacts:/``, ``s3://`` ...).
MLFLOW_URI = re.compile(r"^(runs|models|mlflow-artifacts|dbfs|s3|gs|wasbs|hdfs|https?):/")
#: The file naming a folder as an MLflow model.
MLMODEL_FILE = "MLmodel"
#: Point-cloud columns assumed for a plain N x C array (more columns get c3, c4, ...).
POINT_FIELDS: tuple[str, ...] = ("x", "y", "z", "intensity")

Sample = Frame | Mapping[str, Any]
"""What :meth:`PlaceModel.describe` takes: a ``Frame``, or ``{sensor: data}`` where data is a
``PointCloud``, a ``PolarScan`` or an N x C float array of points (x, y, z, intensity, ...)."""


class ModelLoadError(MprError):
    """A model source that cannot be read."""


@dataclass(frozen=True)
class SensorInput:
    """One input of the network: a recipe sensor and its rendered image."""

    name: str  # the recipe's sensor name (the network's input name)
    source: str  # the dataset sensor (the key in Frame.sensors)
    representation: dict[str, Any]  # the representation's config, as in the recipe
    accepts: tuple[str, ...]  # PointCloud and/or PolarScan
    shape: tuple[int, int, int]  # C x H x W float32 per frame

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "source": self.source,
            "representation": self.representation,
            "accepts": list(self.accepts),
            "shape": list(self.shape),
            "dtype": "float32",
        }


class PlaceModel:
    """A place-recognition model ready to describe raw sensor data.

    ``network`` is the ``torch.nn.Module`` (``mpr.model.PlaceRecognitionModel``); ``spec`` the
    run spec it was built from. The network runs in eval mode on ``device`` at ``precision``
    (``fp32`` | ``bf16`` | ``auto``, see ``mpr.fastpath``); ``compile=True`` also runs it
    through ``torch.compile`` (seconds to compile on the first call, then the fastest path
    for one frame at a time: see the README's "Measured figures").
    """

    def __init__(
        self,
        network: torch.nn.Module,
        spec: RunSpec,
        *,
        source: str = "",
        checkpoint: Path | None = None,
        epoch: int | None = None,
        device: str | None = None,
        precision: str | None = None,
        compile: bool = False,
    ) -> None:
        from .devices import prepare_model, resolve_device
        from .fastpath import check_inference_precision
        from .model import build_representations
        from .views import Renderer

        self.spec = spec
        self.source = source
        self.checkpoint = checkpoint
        self.epoch = epoch
        self.device = resolve_device(device or spec.run.device)
        self.precision = check_inference_precision(precision or spec.run.precision)
        self.compile = bool(compile)
        self.network = prepare_model(network, self.device).eval()
        self.representations = build_representations(spec)
        self.renderer = Renderer(
            self.representations,
            {s: spec.source_of(s) for s in self.representations},
            {s: spec.sensors[s].representation.name for s in self.representations},
        )
        self._runner: Any = None
        self._dims: dict[str, int] | None = None
        if spec.gates:
            warnings.warn(
                f"recipe {spec.name}: the query gate of branch(es) {', '.join(spec.gates)} is "
                "applied by `mpr eval` and `mpr study` only; this model describes every frame "
                "with the branch weights alone (as an ungated query)", stacklevel=2)

    # ---- what the model reads and gives ---------------------------------------------------

    @property
    def recipe_name(self) -> str:
        return self.spec.name

    @property
    def trained(self) -> bool:
        """Were weights loaded (False: the recipe's initial model)?"""
        return self.epoch is not None

    @property
    def inputs(self) -> list[SensorInput]:
        """The network's inputs in order (the order of ``export``'s positional inputs)."""
        out = []
        for name, rep in self.representations.items():
            out.append(SensorInput(
                name=name,
                source=self.spec.source_of(name),
                representation=self.spec.sensors[name].representation.to_mapping(),
                accepts=tuple(t.__name__ for t in rep.accepts),
                shape=tuple(int(v) for v in rep.output_shape),  # type: ignore[arg-type]
            ))
        return out

    @property
    def output_dims(self) -> dict[str, int]:
        """{branch: D, ..., "descriptor": D} (found by one forward pass on zeros)."""
        if self._dims is None:
            zeros = {s.name: np.zeros((1, *s.shape), np.float32) for s in self.inputs}
            out = self._run(zeros)
            self._dims = {k: int(v.shape[1]) for k, v in out.items()}
        return dict(self._dims)

    @property
    def descriptor_dim(self) -> int:
        from .refs import DESCRIPTOR_KEY

        return self.output_dims[DESCRIPTOR_KEY]

    def contract(self) -> dict[str, Any]:
        """The preprocessing contract: inputs (sensor, representation, shape) and output."""
        from .refs import DESCRIPTOR_KEY

        dims = self.output_dims
        return {
            "recipe": self.recipe_name,
            "inputs": [s.as_dict() for s in self.inputs],
            "output": {
                "name": DESCRIPTOR_KEY,
                "dim": dims[DESCRIPTOR_KEY],
                "dtype": "float32",
                "parts": {p: dims[p] for p in self.spec.descriptor_parts},
            },
        }

    def __repr__(self) -> str:
        weights = f"weights of {self.source}" if self.trained else "initial weights"
        return f"PlaceModel({self.recipe_name!r}, {weights}, device={self.device})"

    # ---- rendering ------------------------------------------------------------------------

    def frame_of(self, sample: Sample) -> Frame:
        """``sample`` as a ``Frame`` (a sensor dict becomes a frame at the origin, time 0)."""
        if isinstance(sample, Frame):
            return sample
        if not isinstance(sample, Mapping):
            raise MprError(
                f"a sample is an mpr.frames.Frame or a {{sensor: data}} dict, got "
                f"{type(sample).__name__}"
            )
        sensors: dict[str, SensorData] = {}
        for s in self.inputs:
            key = s.name if s.name in sample else s.source if s.source in sample else None
            if key is None:
                have = ", ".join(map(str, sample)) or "nothing"
                raise MprError(
                    f"the sample has no data for sensor '{s.name}' (dataset sensor "
                    f"'{s.source}', {' or '.join(s.accepts)}); it has: {have}"
                )
            sensors[s.source] = self._sensor_data(s, sample[key])
        return Frame(id="sample", timestamp=0.0, pose=Pose2D(0.0, 0.0, 0.0), sensors=sensors)

    def _sensor_data(self, sensor: SensorInput, value: Any) -> SensorData:
        if isinstance(value, (PointCloud, PolarScan)):
            return value
        arr = np.asarray(value)
        if arr.ndim == 2 and arr.shape[1] >= 3 and "PointCloud" in sensor.accepts:
            extra = tuple(f"c{i}" for i in range(len(POINT_FIELDS), arr.shape[1]))
            return PointCloud(arr.astype(np.float32), (POINT_FIELDS + extra)[: arr.shape[1]])
        raise MprError(
            f"sensor '{sensor.name}': cannot read an array of shape {arr.shape} as "
            f"{' or '.join(sensor.accepts)}; give N x C points (x, y, z, ...) or an "
            "mpr.frames.PolarScan(power, range_resolution, azimuths)"
        )

    def render(self, sample: Sample) -> dict[str, np.ndarray]:
        """{sensor: C x H x W float32} of one sample, through the recipe's representations."""
        frame = self.frame_of(sample)
        return {s: self.renderer.render(s, frame) for s in self.representations}

    # ---- descriptors ----------------------------------------------------------------------

    def _run(self, images: Mapping[str, Any]) -> dict[str, np.ndarray]:
        from .fastpath import prepare_for_inference

        if self._runner is None:
            self._runner = prepare_for_inference(
                self.network, self.device, self.precision, compile=self.compile
            )
        out = self._runner(images)
        return {k: v.detach().float().cpu().numpy() for k, v in out.items()}

    def describe_images(self, images: Mapping[str, Any]) -> np.ndarray:
        """N x D float32 descriptors of rendered images ``{sensor: N x C x H x W}`` (a single
        C x H x W image per sensor gives 1 x D)."""
        from .refs import DESCRIPTOR_KEY

        batch: dict[str, np.ndarray] = {}
        for s in self.inputs:
            if s.name not in images:
                raise MprError(
                    f"rendered images lack sensor '{s.name}'; the model reads "
                    f"{', '.join(i.name for i in self.inputs)}"
                )
            arr = np.asarray(images[s.name], dtype=np.float32)
            if arr.ndim == 3:
                arr = arr[None]
            if arr.ndim != 4 or tuple(arr.shape[1:]) != s.shape:
                shape = " x ".join(map(str, s.shape))
                raise MprError(
                    f"sensor '{s.name}': rendered images must be N x {shape}, got shape "
                    f"{arr.shape}"
                )
            batch[s.name] = np.ascontiguousarray(arr)
        sizes = {len(v) for v in batch.values()}
        if len(sizes) > 1:
            raise MprError(f"sensors have different batch sizes: {sorted(sizes)}")
        return self._run(batch)[DESCRIPTOR_KEY]

    def describe(self, sample: Sample) -> np.ndarray:
        """The D float32 descriptor of one sample (a ``Frame`` or a ``{sensor: data}`` dict)."""
        return self.describe_images(self.render(sample))[0]

    def describe_batch(
        self,
        samples: Iterable[Sample],
        batch_size: int = 32,
        progress: Callable[[int, int], None] | None = None,
    ) -> np.ndarray:
        """N x D float32 descriptors of many samples, ``batch_size`` rendered at a time."""
        if batch_size < 1:
            raise MprError(f"batch_size must be at least 1, got {batch_size}")
        items = list(samples)
        out = np.empty((len(items), self.descriptor_dim), dtype=np.float32)
        for start in range(0, len(items), batch_size):
            chunk = [self.render(s) for s in items[start : start + batch_size]]
            images = {s: np.stack([c[s] for c in chunk]) for s in self.representations}
            out[start : start + len(chunk)] = self.describe_images(images)
            if progress is not None:
                progress(start + len(chunk), len(items))
        return out


# ---- mpr.load ---------------------------------------------------------------------------------


def _registries(registries: Registries | None) -> Registries:
    if registries is not None:
        return registries
    from .plugins import get_registries

    return get_registries()


def _from_checkpoint(
    path: Path, overrides: Sequence[str], registries: Registries, **kw: Any
) -> PlaceModel:
    from .checkpoint import load_checkpoint
    from .evaluation.loading import load_weights
    from .model import build_model
    from .recipe import recipe_from_dict
    from .validate import build_spec

    doc = load_checkpoint(path)
    recipe = recipe_from_dict(doc["recipe"], overrides)
    spec = build_spec(recipe, registries, where=f"{path} (its recipe)")
    network = build_model(spec)
    load_weights(network, doc["model"], path)
    return PlaceModel(network, spec, source=str(path), checkpoint=path,
                      epoch=int(doc.get("epoch", 0)), **kw)


def _from_recipe(
    recipe: str | Path | Mapping[str, Any] | RunSpec, overrides: Sequence[str],
    registries: Registries, **kw: Any,
) -> PlaceModel:
    from .devices import seed_everything
    from .model import build_model
    from .recipe import recipe_from_dict
    from .spec import RunSpec
    from .validate import build_spec, load_spec, with_values

    if isinstance(recipe, RunSpec):
        spec = recipe
        if overrides:
            from .recipe import parse_override

            spec = with_values(spec, {".".join(k): v for k, v in map(parse_override, overrides)})
        source = spec.path or spec.name
    elif isinstance(recipe, Mapping):
        spec = build_spec(recipe_from_dict(recipe, overrides), registries, where="recipe")
        source = spec.name
    else:
        spec = load_spec(recipe, overrides, registries)
        source = recipe
    seed_everything(int(spec.run.seed), deterministic=False)
    return PlaceModel(build_model(spec), spec, source=str(source), **kw)


def mlflow_checkpoint(folder: Path) -> Path:
    """The mpr checkpoint inside a downloaded MLflow model folder (see ``mpr.mlflow_model``)."""
    from .mlflow_model import CHECKPOINT_ARTIFACT

    found = sorted(folder.glob(f"artifacts/{CHECKPOINT_ARTIFACT}")) or sorted(
        folder.glob("**/*.pt")
    )
    if not found:
        raise ModelLoadError(
            f"{folder}: an MLflow model without an mpr checkpoint; mpr.load reads models "
            "logged by mpr (mpr.mlflow_model.log_trained_model)"
        )
    return found[0]


def _from_mlflow(
    uri: str, tracking_uri: str | None, overrides: Sequence[str], registries: Registries,
    **kw: Any,
) -> PlaceModel:
    import mlflow.artifacts

    from .tracking import resolve_uri

    target = resolve_uri(None, tracking_uri)
    tmp = Path(tempfile.mkdtemp(prefix="mpr-model-"))
    try:
        try:
            local = Path(mlflow.artifacts.download_artifacts(
                artifact_uri=uri, dst_path=str(tmp), tracking_uri=target
            ))
        except Exception as exc:  # MLflow raises many kinds (no run, no artifact, no server)
            raise ModelLoadError(
                f"{uri}: cannot download the MLflow model from {target} "
                f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
            ) from None
        model = _from_checkpoint(mlflow_checkpoint(local), overrides, registries, **kw)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    model.source, model.checkpoint = uri, None  # the downloaded file is gone
    return model


def load(
    source: str | Path | Mapping[str, Any] | RunSpec,
    *,
    overrides: Sequence[str] = (),
    device: str | None = None,
    precision: str | None = None,
    compile: bool = False,
    tracking_uri: str | None = None,
    registries: Registries | None = None,
) -> PlaceModel:
    """A :class:`PlaceModel` from a checkpoint, a run folder, a recipe or an MLflow model.

    ``source``: an mpr checkpoint file; a run folder (``checkpoints/last.pt`` inside); a
    recipe file or name (``quickstart/fusion``: the initial, untrained model; also a recipe
    mapping or a ``RunSpec`` made in code); an MLflow
    model URI (``runs:/<run id>/model``, ``models:/<name>/<version>``, resolved in
    ``tracking_uri``, else ``$MLFLOW_TRACKING_URI``, else ``sqlite:///mlflow.db``) or a
    downloaded MLflow model folder. ``overrides`` are ``--set`` style ``key=value`` strings
    applied to the recipe (e.g. ``data.test.town.root=/data/drive``); ``device`` and
    ``precision`` default to the recipe's; ``compile`` runs the network through
    ``torch.compile`` (see :class:`PlaceModel`).
    """
    reg = _registries(registries)
    kw = {"device": device, "precision": precision, "compile": compile}
    if not isinstance(source, (str, Path)):
        return _from_recipe(source, overrides, reg, **kw)
    text = str(source)
    if MLFLOW_URI.match(text):
        return _from_mlflow(text, tracking_uri, overrides, reg, **kw)
    path = Path(text)
    if path.is_dir():
        if (path / MLMODEL_FILE).is_file():
            model = _from_checkpoint(mlflow_checkpoint(path), overrides, reg, **kw)
            model.source = text
            return model
        last = path / "checkpoints" / "last.pt"
        if last.is_file():
            return _from_checkpoint(last, overrides, reg, **kw)
        raise ModelLoadError(
            f"{path}: a folder that is neither an MLflow model (no {MLMODEL_FILE}) nor a run "
            "folder (no checkpoints/last.pt)"
        )
    if path.is_file() and path.suffix.lower() not in (".yaml", ".yml"):
        return _from_checkpoint(path, overrides, reg, **kw)
    return _from_recipe(source, overrides, reg, **kw)
