"""A trained model logged as an MLflow pyfunc model: served descriptors equal the model's, and
mpr.load reads runs:/ and models:/ URIs."""

from __future__ import annotations

from pathlib import Path

import mlflow
import numpy as np
import pytest
import torch
from toys import training as toys

import mpr
from mpr.errors import MprError
from mpr.mlflow_model import MODEL_TAG, log_trained_model
from mpr.model import build_model
from mpr.tracking import Tracker
from mpr.validate import build_spec


@pytest.fixture(autouse=True)
def _toys() -> None:
    toys.register(mpr.get_registries())


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> str:
    """One sqlite store for the module (creating its schema takes seconds)."""
    return f"sqlite:///{tmp_path_factory.mktemp('mlflow') / 'mlflow.db'}"


def toy_spec(tmp_path: Path, store: str, **tracking: object):
    recipe = toys.recipe(tmp_path)
    recipe["tracking"] = {"uri": store, **tracking}
    return build_spec(recipe, mpr.get_registries())


def images(model, n: int) -> dict[str, np.ndarray]:
    data = toys.LoopDataset(frames=24)
    rendered = [model.render(data.load(f"0-{i:03d}")) for i in range(n)]
    return {s.name: np.stack([r[s.name] for r in rendered]) for s in model.inputs}


def test_pyfunc_serves_the_models_descriptors_and_mpr_load_reads_it(tmp_path: Path,
                                                                    store: str) -> None:
    spec = toy_spec(tmp_path, store, registered_model="toy-place-model")
    torch.manual_seed(5)
    network = build_model(spec)
    with Tracker(spec.to_mapping(), experiment="pyfunc") as tracker:
        logged = log_trained_model(tracker, network, spec, epoch=2)
    assert logged is not None and logged.uri == f"runs:/{tracker.run_id}/model"
    assert (logged.registered_name, logged.version) == ("toy-place-model", "1")
    ours = mpr.api.PlaceModel(network, spec, device="cpu")
    batch = images(ours, 3)
    want = ours.describe_images(batch)

    mlflow.set_tracking_uri(spec.tracking.uri)
    try:
        served = mlflow.pyfunc.load_model(logged.uri)
        got = served.predict(batch)
        by_name = mlflow.pyfunc.load_model("models:/toy-place-model/1").predict(batch)
    finally:
        mlflow.set_tracking_uri(None)
    np.testing.assert_allclose(got, want, atol=1e-6)
    np.testing.assert_allclose(by_name, want, atol=1e-6)
    inputs = served.metadata.get_input_schema().inputs
    assert [(i.name, i.shape) for i in inputs] == [("lidar", (-1, 1, 8, 16)),
                                                   ("radar", (-1, 1, 4, 8))]
    assert served.metadata.get_output_schema().inputs[0].shape == (-1, 8)

    loaded = mpr.load(logged.uri, tracking_uri=spec.tracking.uri)
    assert loaded.trained and loaded.epoch == 2 and loaded.source == logged.uri
    frame = toys.LoopDataset(frames=24).load("1-004")
    np.testing.assert_allclose(loaded.describe(frame), ours.describe(frame), atol=1e-6)
    run = mlflow.tracking.MlflowClient(spec.tracking.uri).get_run(tracker.run_id)
    assert run.data.tags[MODEL_TAG] == logged.uri


def test_disabled_tracking_logs_nothing_and_bad_uris_are_named(tmp_path: Path,
                                                               store: str) -> None:
    spec = toy_spec(tmp_path, store, enabled=False)
    with Tracker(spec.to_mapping()) as tracker:
        assert log_trained_model(tracker, build_model(spec), spec) is None
    with pytest.raises(MprError, match="cannot download the MLflow model"):
        mpr.load("runs:/0123456789abcdef/model", tracking_uri=store)


def test_training_logs_its_final_model(tmp_path: Path, store: str) -> None:
    from mpr.training import train

    recipe = toys.recipe(tmp_path, epochs=1)
    recipe["tracking"] = {"uri": store, "experiment": "pyfunc-training"}
    spec = build_spec(recipe, mpr.get_registries())
    result = train(spec, quiet=True)
    run = mlflow.tracking.MlflowClient(store).get_run(result.run_id)
    assert run.data.tags[MODEL_TAG] == f"runs:/{result.run_id}/model"
    trained = mpr.load(f"runs:/{result.run_id}/model", tracking_uri=store)
    from_checkpoint = mpr.load(result.checkpoint)
    assert trained.epoch == 1
    frame = toys.LoopDataset(frames=24).load("0-002")
    np.testing.assert_allclose(trained.describe(frame), from_checkpoint.describe(frame),
                               atol=1e-6)


def test_pyfunc_class_is_made_without_an_mlflow_warning() -> None:
    import importlib
    import warnings

    import mpr.mlflow_model as module

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importlib.reload(module)
    assert not [w for w in caught if "type hint" in str(w.message).lower()], [
        str(w.message) for w in caught]
