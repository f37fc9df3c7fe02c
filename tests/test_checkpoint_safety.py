"""Checkpoints never run code: the safe format, the explicit migration of version-1 files, and
writes that fail cleanly (a full disk leaves the last good checkpoint and no ``.tmp``)."""

import errno
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from optionrl.train import checkpoint
from optionrl.train.checkpoint import (
    CheckpointError,
    CheckpointWriteError,
    load_checkpoint,
    migrate_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "docs" / "checkpoints" / "snake_ppoc.pt"
#: the first shipped checkpoint (lagged snake), saved before env.batch_arg
SHIPPED_LAGGED = REPO / "docs" / "checkpoints" / "snake_ppoc_lagged.pt"


class WritesAFile:
    """A pickled object whose unpickling writes a file: what a crafted checkpoint would do."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self):
        return (Path.write_text, (self.target, "pwned"))


def test_malicious_checkpoint_runs_nothing_and_says_what_the_file_is(tmp_path):
    marker = tmp_path / "marker.txt"
    bad = tmp_path / "shared.pt"
    torch.save({"format_version": 2, "model": {}, "payload": WritesAFile(marker)}, bad)
    with pytest.raises(CheckpointError, match=r"shared\.pt holds pickled Python objects") as err:
        load_checkpoint(bad)
    assert not marker.exists()
    assert "optionrl-checkpoint migrate" in str(err.value) and "--trusted" in str(err.value)


def test_a_raw_pickle_is_refused_without_running(tmp_path):
    marker = tmp_path / "marker.txt"
    bad = tmp_path / "raw.pt"
    bad.write_bytes(pickle.dumps(WritesAFile(marker)))
    with pytest.raises(CheckpointError):
        load_checkpoint(bad)
    assert not marker.exists()


def test_saved_state_loads_with_torch_weights_only(tmp_path):
    path = save_checkpoint(
        tmp_path / "last.pt",
        {"model": {"w": torch.arange(3)}, "rng": rng_state(), "config": {"a": {"b": [1, 2.5]}}},
    )
    raw = torch.load(path, weights_only=True)  # must not raise
    assert raw["format_version"] == checkpoint.FORMAT_VERSION
    assert isinstance(raw["config_yaml"], str) and "b:" in raw["config_yaml"]
    assert load_checkpoint(path)["config"] == {"a": {"b": [1, 2.5]}}


def test_rng_state_survives_the_safe_format(tmp_path):
    path = save_checkpoint(tmp_path / "rng.pt", {"rng": rng_state()})
    expected = (np.random.rand(3), torch.rand(3), __import__("random").random())  # noqa: NPY002
    set_rng_state(load_checkpoint(path)["rng"])
    # the generators continue from the saved state: the same draws again
    assert np.array_equal(np.random.rand(3), expected[0])  # noqa: NPY002
    assert torch.equal(torch.rand(3), expected[1])
    assert __import__("random").random() == expected[2]


def _version_1_file(path: Path, target: str) -> None:
    """A checkpoint as optionrl 0.1 wrote it: pickled numpy RNG state and old module paths."""
    import random

    torch.save(
        {
            "format_version": 1,
            "model": {"w": torch.ones(2)},
            "rng": {
                "python": random.getstate(),
                "numpy": np.random.get_state(),  # noqa: NPY002
                "torch": torch.get_rng_state(),
            },
            "config": {"env": {"factory": {"_target_": target}}},
        },
        path,
    )


def test_version_1_needs_explicit_migration_then_loads_with_new_module_paths(tmp_path):
    old, new = tmp_path / "old.pt", tmp_path / "new.pt"
    _version_1_file(old, "envs.tasks.snake_goal.make_snake_goal_env")
    with pytest.raises(CheckpointError, match=r"old\.pt holds pickled Python objects"):
        load_checkpoint(old)
    migrate_checkpoint(old, new)
    state = load_checkpoint(new)
    assert state["format_version"] == checkpoint.FORMAT_VERSION
    target = state["config"]["env"]["factory"]["_target_"]
    assert target == "optionrl_envs.tasks.snake_goal.make_snake_goal_env"
    set_rng_state(state["rng"])  # the converted RNG state is usable


def test_migrate_command_demands_trust(tmp_path):
    old = tmp_path / "old.pt"
    _version_1_file(old, "envs.four_rooms.FourRoomsEnv")
    cmd = [sys.executable, "-m", "optionrl.train.checkpoint", "migrate", str(old)]
    refused = subprocess.run([*cmd, str(tmp_path / "a.pt")], capture_output=True, text=True)
    assert refused.returncode == 2 and "--trusted" in refused.stderr
    assert not (tmp_path / "a.pt").exists()
    done = subprocess.run(
        [*cmd, str(tmp_path / "b.pt"), "--trusted"], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert "unsafe (pickle) loader" in done.stderr
    assert load_checkpoint(tmp_path / "b.pt")["model"]["w"].tolist() == [1.0, 1.0]


@pytest.mark.parametrize("path", [SHIPPED, SHIPPED_LAGGED], ids=["paper_kf", "lagged"])
def test_shipped_checkpoints_are_in_the_safe_format(path):
    torch.load(path, weights_only=True)
    state = load_checkpoint(path)
    assert state["config"]["env"]["factory"]["_target_"].startswith("optionrl_envs.")


def test_a_saved_native_batch_size_is_moved_to_env_num_envs():
    """Configs saved before env.batch_arg kept a resolved copy of num_envs in the factory (which
    an env override of num_envs alone then missed); loading moves it out."""
    env = {"batching": "native", "num_envs": 8, "factory": {"_target_": "x.f", "num_envs": 8}}
    upgraded = checkpoint.upgrade_config({"seed": 0, "env": env})
    assert upgraded["env"] == {
        "batching": "native",
        "num_envs": 8,
        "batch_arg": "num_envs",
        "factory": {"_target_": "x.f"},
    }
    assert env["factory"]["num_envs"] == 8  # the input is not modified
    rooms = {"batching": "native", "num_envs": 2, "factory": {"batch_size": 2}}
    assert checkpoint.upgrade_config({"env": rooms})["env"]["batch_arg"] == "batch_size"
    serial = {"batching": "serial", "num_envs": 2, "factory": {"num_envs": 5}}
    assert checkpoint.upgrade_config({"env": serial})["env"] == serial  # not a native batch
    for path in (SHIPPED_LAGGED, SHIPPED):
        shipped = load_checkpoint(path)["config"]["env"]
        assert shipped["batch_arg"] == "num_envs" and "num_envs" not in shipped["factory"]


def test_full_disk_keeps_the_last_good_checkpoint_and_leaves_no_tmp(tmp_path, monkeypatch):
    path = save_checkpoint(tmp_path / "last.pt", {"model": {"w": torch.zeros(4)}})

    def disk_full(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"partial")  # half a file reached the disk
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(f))

    monkeypatch.setattr(torch, "save", disk_full)
    with pytest.raises(CheckpointWriteError, match=r"could not write checkpoint .*last\.pt.*space"):
        save_checkpoint(path, {"model": {"w": torch.ones(4)}})
    monkeypatch.undo()
    assert torch.equal(load_checkpoint(path)["model"]["w"], torch.zeros(4))
    assert list(tmp_path.glob("*.tmp")) == []
