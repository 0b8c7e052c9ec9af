"""Trained models as MLflow ``pyfunc`` models: served by ``mlflow models serve`` or
``mlflow.pyfunc.load_model(uri).predict(...)``, and loaded by ``mpr.load(uri)``.

:func:`log_trained_model` writes, under the run's artifact path ``model``:

- ``MLmodel`` with the ``python_function`` flavour and a tensor signature: one float32 input
  ``N x C x H x W`` per recipe sensor (the rendered images, named after the sensors) and the
  output ``descriptor`` ``N x D`` float32;
- ``artifacts/checkpoint.pt``: a weights-only mpr checkpoint (resolved recipe, model state,
  epoch), the file ``mpr.load`` reads;
- the model's code, ``mlflow_pyfunc.py`` (MLflow's "models from code": nothing is pickled),
  which makes an :class:`MprPyfuncModel` (so mpr must be installed where the model is
  served), and ``requirements.txt`` pinning mpr and torch.

``predict`` takes ``{sensor: N x C x H x W float32}`` (or one array when the model has one
sensor) and returns ``N x D``: the representations are not part of the served model (see
``docs/deployment.md``). With ``tracking.registered_model`` set in the recipe (or
``registered_model=``), a new version of that registered model is created from the run.
"""

from __future__ import annotations

import copy
import shutil
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mlflow.pyfunc
import numpy as np

from .errors import MprError

if TYPE_CHECKING:  # pragma: no cover
    from torch import nn

    from .api import PlaceModel
    from .spec import RunSpec

#: The model's folder in the run's artifacts (``runs:/<run id>/model``).
ARTIFACT_PATH = "model"
#: The checkpoint's name among the model's artifacts.
CHECKPOINT_ARTIFACT = "checkpoint.pt"
#: Run tag holding the model's URI.
MODEL_TAG = "mpr.model_uri"
#: The model's code (MLflow "models from code"): it builds an :class:`MprPyfuncModel`.
CODE_FILE = Path(__file__).with_name("mlflow_pyfunc.py")


# MLflow checks ``predict``'s type hints when the class is created and warns when there are
# none (a warning no ``catch_warnings`` outside silences: MLflow re-enables it). An ndarray
# hint is one it derives no schema from, so the input is checked against the logged
# signature only, which is what is wanted; ``{sensor: array}`` mappings are accepted too.
class MprPyfuncModel(mlflow.pyfunc.PythonModel):
    """Descriptors from rendered sensor images (``mlflow.pyfunc``)."""

    def load_context(self, context: Any) -> None:
        from .api import load

        self.model: PlaceModel = load(context.artifacts["checkpoint"])

    def predict(  # type: ignore[no-untyped-def]
        self, context, model_input: np.ndarray, params=None
    ):
        """N x D descriptors of ``{sensor: N x C x H x W}`` (or of one sensor's array)."""
        names = [s.name for s in self.model.inputs]
        if isinstance(model_input, np.ndarray):
            if len(names) != 1:
                raise MprError(f"this model reads {len(names)} sensors ({', '.join(names)}): "
                               "pass {sensor: array}")
            model_input = {names[0]: model_input}
        if hasattr(model_input, "to_dict") and not isinstance(model_input, dict):
            raise MprError("pass the rendered images as {sensor: N x C x H x W float32 array} "
                           "(a tensor input, e.g. {'inputs': {...}} to the REST API)")
        return self.model.describe_images(dict(model_input))


@dataclass(frozen=True)
class LoggedModel:
    """Where :func:`log_trained_model` put the model."""

    run_id: str
    uri: str  # runs:/<run id>/model
    registered_name: str | None = None
    version: str | None = None


def signature(model: PlaceModel) -> Any:
    """The tensor signature: one float32 N x C x H x W input per sensor, N x D output."""
    from mlflow.models.signature import ModelSignature
    from mlflow.types.schema import Schema, TensorSpec

    from .refs import DESCRIPTOR_KEY

    inputs = Schema([TensorSpec(np.dtype(np.float32), (-1, *s.shape), s.name)
                     for s in model.inputs])
    outputs = Schema([TensorSpec(np.dtype(np.float32), (-1, model.descriptor_dim),
                                 DESCRIPTOR_KEY)])
    return ModelSignature(inputs=inputs, outputs=outputs)


def requirements() -> list[str]:
    """What serving needs: this mpr and torch (no inference of the environment, which is
    slow and picks up everything imported)."""
    import torch

    from . import __version__

    return [f"mpr=={__version__}", f"torch=={torch.__version__.split('+')[0]}"]


def save_pyfunc(model: PlaceModel, folder: Path, epoch: int = 0) -> Path:
    """Write ``model`` as an MLflow pyfunc model folder (see the module docstring)."""
    from .checkpoint import save_checkpoint

    tmp = Path(tempfile.mkdtemp(prefix="mpr-pyfunc-"))
    try:
        ckpt = save_checkpoint(tmp / CHECKPOINT_ARTIFACT, {
            "recipe": model.spec.to_mapping(),
            "model": {k: v.detach().cpu() for k, v in model.network.state_dict().items()},
            "epoch": int(epoch if model.epoch is None else model.epoch),
        })
        with warnings.catch_warnings():  # no input example: the signature says it all
            warnings.simplefilter("ignore", UserWarning)
            mlflow.pyfunc.save_model(
                str(folder), python_model=str(CODE_FILE),
                artifacts={"checkpoint": str(ckpt)}, signature=signature(model),
                pip_requirements=requirements(),
                metadata={"mpr.recipe": model.recipe_name, "mpr.contract": model.contract()},
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def _as_place_model(model: Any, spec: RunSpec | None) -> PlaceModel:
    from .api import PlaceModel

    if isinstance(model, PlaceModel):
        return model
    if spec is None:
        raise MprError("log_trained_model needs the run spec with a bare network")
    from .model import retrieval_weights

    # a CPU copy: the caller's network (a trainer's, say) keeps its device and mode; a
    # trainer's network has no branch weights, the model that is served does
    network = copy.deepcopy(model).cpu()
    if hasattr(network, "descriptor_weights"):
        network.descriptor_weights = retrieval_weights(spec)
    return PlaceModel(network, spec, device="cpu", precision="fp32")


def log_trained_model(
    tracker_or_run_id: Any,
    model: PlaceModel | nn.Module,
    spec: RunSpec | None = None,
    *,
    epoch: int = 0,
    registered_model: str | None = None,
    tracking_uri: str | None = None,
    artifact_path: str = ARTIFACT_PATH,
) -> LoggedModel | None:
    """Log ``model`` (a ``PlaceModel``, or a network with its ``spec``) as the pyfunc model
    ``runs:/<run id>/model`` of a run, and register it when asked.

    ``tracker_or_run_id`` is an open ``mpr.tracking.Tracker`` (nothing is logged when its
    tracking is disabled: returns None) or a run id in ``tracking_uri`` (default: the
    recipe's, as for a run). ``registered_model`` defaults to the recipe's
    ``tracking.registered_model``.
    """
    from .tracking import TrackingError, get_client, resolve_uri

    place = _as_place_model(model, spec)
    if isinstance(tracker_or_run_id, str):
        run_id = tracker_or_run_id
        uri = resolve_uri(place.spec.to_mapping(), tracking_uri)
    else:
        if not tracker_or_run_id.enabled or tracker_or_run_id.run_id is None:
            return None
        run_id, uri = tracker_or_run_id.run_id, tracker_or_run_id.uri
    name = registered_model or getattr(place.spec.tracking, "registered_model", None)
    client = get_client(uri)
    tmp = Path(tempfile.mkdtemp(prefix="mpr-model-"))
    try:
        folder = save_pyfunc(place, tmp / artifact_path, epoch)
        try:
            client.log_artifacts(run_id, str(folder), artifact_path)
            client.set_tag(run_id, MODEL_TAG, f"runs:/{run_id}/{artifact_path}")
        except Exception as exc:  # MLflow raises many kinds
            raise TrackingError(f"MLflow ({uri}): cannot log the model of run {run_id}: "
                                f"{exc}") from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    logged = LoggedModel(run_id, f"runs:/{run_id}/{artifact_path}")
    if not name:
        return logged
    return _register(client, uri, logged, name, artifact_path)


def _register(client: Any, uri: str, logged: LoggedModel, name: str, path: str) -> LoggedModel:
    from mlflow.exceptions import MlflowException

    from .tracking import TrackingError

    try:
        try:
            client.create_registered_model(name)
        except MlflowException as exc:
            if "RESOURCE_ALREADY_EXISTS" not in str(exc.error_code):
                raise
        source = f"{client.get_run(logged.run_id).info.artifact_uri}/{path}"
        version = client.create_model_version(name, source, run_id=logged.run_id)
    except Exception as exc:  # MLflow raises many kinds
        raise TrackingError(f"MLflow ({uri}): cannot register the model as '{name}': "
                            f"{exc}") from exc
    return LoggedModel(logged.run_id, logged.uri, name, str(version.version))
