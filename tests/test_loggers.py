"""Every logger backend writes what the csv logger writes: the same scalar names at the same
steps with the same values (TensorBoard event files, an MLflow local file store, Weights &
Biases in offline mode). Needs the ``loggers`` extra (``pip install -e .[loggers]``)."""

import csv
import json

import pytest

from optionrl.apps.train import compose_config, run
from optionrl.train.trainer import CLOCK_METRICS

RUN = ["experiment=tiny", "eval.every=0", "total_frames=192"]


@pytest.fixture(scope="module")
def csv_scalars(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("csv")
    run(compose_config([*RUN, f"run_dir={run_dir}", "logger=csv"]))
    root = run_dir / "logs" / "optionrl" / "scalars"
    scalars = {}
    for path in root.rglob("*.csv"):
        with path.open() as f:
            rows = [(int(step), float(value)) for step, value in csv.reader(f)]
        scalars[path.relative_to(root).with_suffix("").as_posix()] = rows
    return scalars


def compare(written: dict[str, list[tuple[int, float]]], expected: dict, clock=CLOCK_METRICS):
    assert sorted(written) == sorted(expected)
    for name, rows in expected.items():
        assert [s for s, _ in written[name]] == [s for s, _ in rows], name
        if name not in clock:
            for (_, a), (_, b) in zip(written[name], rows, strict=True):
                assert a == pytest.approx(b, rel=1e-6, abs=1e-9, nan_ok=True), name


def test_tensorboard_writes_what_csv_writes(tmp_path, csv_scalars):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run(compose_config([*RUN, f"run_dir={tmp_path}", "logger=tensorboard"]))
    events = EventAccumulator(str(tmp_path / "logs" / "optionrl")).Reload()
    written = {
        tag: [(e.step, e.value) for e in events.Scalars(tag)] for tag in events.Tags()["scalars"]
    }
    compare(written, csv_scalars)


def test_mlflow_local_store_writes_what_csv_writes(tmp_path, csv_scalars):
    mlflow = pytest.importorskip("mlflow")
    run(compose_config([*RUN, f"run_dir={tmp_path}", "logger=mlflow"]))
    client = mlflow.tracking.MlflowClient(tracking_uri=(tmp_path / "logs").as_uri())
    experiment = client.get_experiment_by_name("optionrl")
    (logged_run,) = client.search_runs([experiment.experiment_id])
    written = {
        name: [(m.step, m.value) for m in client.get_metric_history(logged_run.info.run_id, name)]
        for name in logged_run.data.metrics
    }
    compare(written, csv_scalars)


def wandb_history(run_file) -> dict[str, list[tuple[int, float]]]:
    """``{name: [(step, value), ...]}`` from an offline run's ``.wandb`` record file (TorchRL's
    WandbLogger logs each scalar with its step under ``<prefix>/step``)."""
    from wandb.proto import wandb_internal_pb2
    from wandb.sdk.internal import datastore

    store = datastore.DataStore()
    store.open_for_scan(str(run_file))
    history: dict[str, list[tuple[int, float]]] = {}
    while (data := store.scan_data()) is not None:
        record = wandb_internal_pb2.Record()
        record.ParseFromString(data)
        if record.WhichOneof("record_type") != "history":
            continue
        row = {
            item.key or "/".join(item.nested_key): json.loads(item.value_json)
            for item in record.history.item
        }
        for name, value in row.items():
            if name.startswith("_") or name == "step" or name.endswith("/step"):
                continue
            prefix, sep, _ = name.rpartition("/")
            history.setdefault(name, []).append((row[f"{prefix}{sep}step"], value))
    return history


def test_wandb_offline_writes_what_csv_writes(tmp_path, csv_scalars, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    overrides = ["logger=wandb", "+logger.kwargs.wandb_kwargs.offline=true"]
    run(compose_config([*RUN, f"run_dir={tmp_path}", *overrides]))
    (run_file,) = (tmp_path / "logs").rglob("offline-run-*/*.wandb")
    compare(wandb_history(run_file), csv_scalars)


def test_a_fresh_start_drops_the_rows_of_an_attempt_killed_before_its_first_checkpoint(
    tmp_path, csv_scalars
):
    stale = tmp_path / "logs" / "optionrl" / "scalars"
    stale.mkdir(parents=True)
    (stale / "episode_return.csv").write_text("64,-1.0\n128,-2.0\n")  # no checkpoint was written
    (stale / "gone_metric.csv").write_text("64,3.0\n")
    run(compose_config([*RUN, f"run_dir={tmp_path}", "logger=csv", "resume=auto"]))
    written = {
        path.relative_to(stale).with_suffix("").as_posix(): [
            (int(step), float(value)) for step, value in csv.reader(path.open())
        ]
        for path in stale.rglob("*.csv")
    }
    compare(written, csv_scalars)  # exactly one clean run's rows
