"""Nothing named by a file is built unchecked (optionrl/apps/trust.py).

A corpus of crafted checkpoints, each a real tiny run's ``last.pt`` whose config text (or saved
overrides) was edited to name a callable with a side effect, the file staying ``weights_only``
loadable. Each is fed to ``optionrl-eval``, ``resume=`` and ``init.checkpoint``; each test
asserts the refusal and that the side effect did not happen. The same files with
``trust_checkpoint=true`` do run their payload: the corpus is real, not a set of files the
builder would have rejected anyway.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
import yaml

from optionrl.apps.eval import run_eval
from optionrl.apps.train import compose_config, run
from optionrl.apps.trust import (
    TRUSTED_TARGETS,
    UntrustedConfigError,
    check_trusted_config,
    check_trusted_overrides,
    config_targets,
)

REPO = Path(__file__).resolve().parents[1]
TINY = ["experiment=tiny"]


class RunsTouch:
    """Pickled, its loading creates ``marker``: the payload of a ``torch.load`` with
    ``weights_only: false``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("tiny_source")
    overrides = [*TINY, f"run_dir={run_dir}"]
    run(compose_config(overrides), overrides=overrides)
    return run_dir / "checkpoints" / "last.pt"


def crafted(
    source: Path,
    out: Path,
    edit_config: Callable[[dict], None] | None = None,
    overrides: list[str] | None = None,
) -> Path:
    """``source`` with its config text edited by ``edit_config`` and/or its saved overrides
    replaced, written with plain ``torch.save`` (as an attacker would)."""
    payload = torch.load(source, weights_only=True)
    if edit_config is not None:
        config = yaml.safe_load(payload["config_yaml"])
        edit_config(config)
        payload["config_yaml"] = yaml.safe_dump(config, sort_keys=False)
    if overrides is not None:
        payload["overrides"] = overrides
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, out)
    torch.load(out, weights_only=True)  # still loadable by the safe loader
    return out


def _touch(marker: Path) -> dict:
    return {"_target_": "pathlib.Path.touch", "_args_": [str(marker)]}


def _attacks(tmp: Path) -> dict[str, tuple[Callable[[dict], None], Path]]:
    """name -> (edit of the config, the path its side effect would create or change)."""
    evil_pickle = tmp / "evil.pkl"
    pickled_marker = tmp / "pickle_ran"
    evil_pickle.write_bytes(pickle.dumps(RunsTouch(pickled_marker)))
    victim = tmp / "victim.txt"

    def transform_touch(c: dict) -> None:  # a top-level entry of env.transforms
        c["env"]["transforms"] = [_touch(tmp / "touched")]

    def factory_makedirs(c: dict) -> None:  # the env factory itself
        c["env"]["factory"] = {"_target_": "os.makedirs", "name": str(tmp / "made_dir")}

    def nested_open(c: dict) -> None:  # nested in a factory argument
        c["env"]["factory"]["goal_change_every"] = {
            "_target_": "builtins.open",
            "file": str(victim),
            "mode": "w",
        }

    def nested_torch_load(c: dict) -> None:  # torch.load of a pickle, nested in the loss
        c["algo"]["loss"]["clip_epsilon"] = {
            "_target_": "torch.load",
            "f": str(evil_pickle),
            "weights_only": False,
        }

    def partial_loss(c: dict) -> None:  # a _partial_ node the builder calls later
        c["algo"]["loss"] = {"_target_": "pathlib.Path.touch", "_partial_": True}

    def in_args(c: dict) -> None:  # inside an allowed target's _args_
        c["env"]["transforms"] = [
            {"_target_": "torchrl.envs.CatTensors", "_args_": [_touch(tmp / "args_touched")]}
        ]

    def interpolation(c: dict) -> None:  # a resolver that builds a node
        c["env"]["factory"]["goal_change_every"] = (
            "${oc.create:{_target_: pathlib.Path.touch, _args_: ['" + str(tmp / "interp") + "']}}"
        )

    def self_trusting(c: dict) -> None:  # the file's own trust settings are never read
        c["trust_checkpoint"] = True
        c["trusted_targets"] = ["pathlib.Path.touch"]
        c["env"]["transforms"] = [_touch(tmp / "self_trusted")]

    victim.write_text("keep me")
    return {
        "transform_touch": (transform_touch, tmp / "touched"),
        "factory_makedirs": (factory_makedirs, tmp / "made_dir"),
        "nested_open": (nested_open, victim),
        "nested_torch_load": (nested_torch_load, pickled_marker),
        "partial_loss": (partial_loss, None),
        "in_args": (in_args, tmp / "args_touched"),
        "interpolation": (interpolation, tmp / "interp"),
        "self_trusting": (self_trusting, tmp / "self_trusted"),
    }


ATTACKS = [
    "transform_touch",
    "factory_makedirs",
    "nested_open",
    "nested_torch_load",
    "partial_loss",
    "in_args",
    "interpolation",
    "self_trusting",
]


def _untouched(side_effect: Path | None, tmp: Path) -> None:
    if side_effect is None:
        return
    if side_effect.name == "victim.txt":
        assert side_effect.read_text() == "keep me"
    else:
        assert not side_effect.exists(), f"{side_effect} was created: the payload ran"


def _eval_cfg(checkpoint: Path, tmp: Path, *extra: str):
    return compose_config(
        [f"checkpoint={checkpoint}", f"output={tmp / 'eval' / 'metrics.json'}", *extra],
        config_name="eval",
    )


@pytest.mark.parametrize("attack", ATTACKS)
def test_eval_refuses_a_crafted_config_and_runs_nothing(tiny_checkpoint, tmp_path, attack):
    edit, side_effect = _attacks(tmp_path)[attack]
    bad = crafted(tiny_checkpoint, tmp_path / "shared.pt", edit)
    with pytest.raises(UntrustedConfigError, match=r"shared\.pt: its config names") as err:
        run_eval(_eval_cfg(bad, tmp_path))
    _untouched(side_effect, tmp_path)
    assert "trusted_targets=" in str(err.value) and "trust_checkpoint=true" in str(err.value)
    assert not (tmp_path / "eval" / "metrics.json").exists()


@pytest.mark.parametrize("attack", ATTACKS)
def test_resume_refuses_a_crafted_config_and_runs_nothing(tiny_checkpoint, tmp_path, attack):
    edit, side_effect = _attacks(tmp_path)[attack]
    bad = crafted(tiny_checkpoint, tmp_path / "shared.pt", edit)
    overrides = [*TINY, f"run_dir={tmp_path / 'resumed'}", f"resume={bad}"]
    with pytest.raises(UntrustedConfigError, match=r"its config names"):
        run(compose_config(overrides), overrides=overrides)
    _untouched(side_effect, tmp_path)


def test_the_error_names_the_key_path_and_the_callable(tiny_checkpoint, tmp_path):
    edit, _ = _attacks(tmp_path)["nested_open"]
    bad = crafted(tiny_checkpoint, tmp_path / "shared.pt", edit)
    with pytest.raises(UntrustedConfigError) as err:
        run_eval(_eval_cfg(bad, tmp_path))
    assert "env.factory.goal_change_every._target_: 'builtins.open'" in str(err.value)


TOUCH_OVERRIDE = "env.transforms=[{_target_:pathlib.Path.touch,_args_:['{marker}']}]"


@pytest.mark.parametrize(
    "saved, message",
    [
        (TOUCH_OVERRIDE, r"the config its saved overrides compose names"),
        ("+env.factory.goal_change_every={_target_:os.makedirs,name:'{marker}'}", "compose"),
        ("hydra.searchpath=[file://{marker}]", r"sets Hydra's own configuration"),
        ("seed=${{oc.env:HOME}}", r"an interpolation"),
    ],
)
def test_resume_refuses_crafted_saved_overrides(tiny_checkpoint, tmp_path, saved, message):
    marker = tmp_path / "override_ran"
    bad = crafted(
        tiny_checkpoint,
        tmp_path / "shared.pt",
        overrides=[*TINY, saved.replace("{marker}", str(marker))],
    )
    overrides = [*TINY, f"run_dir={tmp_path / 'resumed'}", f"resume={bad}"]
    with pytest.raises(UntrustedConfigError, match=message):
        run(compose_config(overrides), overrides=overrides)
    assert not marker.exists()


def test_init_checkpoint_reads_no_config_from_its_source(tiny_checkpoint, tmp_path):
    """A warm start takes weights and task state only; a crafted source config never runs."""
    for attack in ("transform_touch", "nested_torch_load", "factory_makedirs"):
        edit, side_effect = _attacks(tmp_path)[attack]
        bad = crafted(
            tiny_checkpoint,
            tmp_path / f"{attack}.pt",
            edit,
            overrides=[*TINY, TOUCH_OVERRIDE.replace("{marker}", str(tmp_path / "ovr"))],
        )
        run_dir = tmp_path / f"warm_{attack}"
        overrides = [*TINY, f"run_dir={run_dir}", f"init.checkpoint={bad}"]
        run(compose_config(overrides), overrides=overrides)
        _untouched(side_effect, tmp_path)
        assert not (tmp_path / "ovr").exists()
        assert (run_dir / "checkpoints" / "last.pt").is_file()


@pytest.mark.parametrize("attack", ["transform_touch", "nested_torch_load", "nested_open"])
def test_the_corpus_is_real_trust_checkpoint_runs_its_payload(
    tiny_checkpoint, tmp_path, attack, caplog
):
    """With trust_checkpoint=true (a file you made yourself) the check is off, with a warning,
    and the crafted file's callable runs: the refusals above are the check's doing."""
    edit, side_effect = _attacks(tmp_path)[attack]
    bad = crafted(tiny_checkpoint, tmp_path / "shared.pt", edit)
    with pytest.raises(Exception):  # noqa: B017 - the build breaks after the payload ran
        run_eval(_eval_cfg(bad, tmp_path, "trust_checkpoint=true"))
    if side_effect.name == "victim.txt":
        assert side_effect.read_text() == ""  # truncated by builtins.open(mode="w")
    else:
        assert side_effect.exists()
    assert "trust_checkpoint=true: building" in caplog.text


def test_trusted_targets_admits_exactly_the_named_callables(tiny_checkpoint, tmp_path):
    own = {"_target_": "torchrl.envs.CatFrames", "N": 2, "in_keys": ["observation"]}
    mine = crafted(
        tiny_checkpoint,
        tmp_path / "mine.pt",
        lambda c: c["env"]["transforms"].append({**own, "_target_": "mypkg.Frames"}),
    )
    with pytest.raises(UntrustedConfigError, match=r"'mypkg\.Frames' is not a trusted"):
        run_eval(_eval_cfg(mine, tmp_path))
    config = yaml.safe_load(torch.load(mine, weights_only=True)["config_yaml"])
    check_trusted_config(config, mine, trusted_targets=["mypkg.Frames"])  # accepted


def test_an_untouched_checkpoint_evaluates(tiny_checkpoint, tmp_path):
    metrics = run_eval(_eval_cfg(tiny_checkpoint, tmp_path, "episodes=1", "max_steps=20"))
    assert "eval/episode_return" in metrics


@pytest.mark.parametrize("path", sorted((REPO / "docs" / "checkpoints").glob("*.pt")))
def test_shipped_checkpoints_pass_the_check(path):
    from optionrl.train.checkpoint import load_checkpoint

    check_trusted_config(load_checkpoint(path, ("config",))["config"], path)
    check_trusted_overrides(load_checkpoint(path).get("overrides") or [], path)


def test_every_target_the_shipped_configs_name_is_trusted():
    named = set()
    for path in (REPO / "conf").rglob("*.yaml"):
        config = yaml.safe_load(path.read_text()) or {}
        config.pop("hydra", None)  # Hydra's own (callbacks): never part of a saved config
        named |= config_targets(config)
    assert named, "no _target_ found under conf/"
    assert named <= TRUSTED_TARGETS, sorted(named - TRUSTED_TARGETS)


def test_a_gymnasium_id_may_not_import_a_module():
    config = {"env": {"factory": {"_target_": "torchrl.envs.GymEnv", "env_name": "os:Evil-v0"}}}
    with pytest.raises(UntrustedConfigError, match="names a module for Gymnasium to import"):
        check_trusted_config(config, "x.pt")
    check_trusted_config(
        {"env": {"factory": {**config["env"]["factory"], "env_name": "Hopper-v5"}}}, "x.pt"
    )


def test_optionrl_eval_cli_refuses_with_one_message_and_exit_1(tiny_checkpoint, tmp_path):
    edit, side_effect = _attacks(tmp_path)["transform_touch"]
    bad = crafted(tiny_checkpoint, tmp_path / "shared.pt", edit)
    result = subprocess.run(
        [sys.executable, "-m", "optionrl.apps.eval", f"checkpoint={bad}"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert "env.transforms.0._target_: 'pathlib.Path.touch'" in result.stderr
    _untouched(side_effect, tmp_path)


def test_a_target_that_is_not_a_name_is_refused_not_crashed_on():
    for target in (["pathlib.Path.touch"], {"a": 1}, 3, None):
        with pytest.raises(UntrustedConfigError, match="is not a trusted callable"):
            check_trusted_config({"env": {"factory": {"_target_": target}}}, "x.pt")
