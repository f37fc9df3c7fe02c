"""A sweep job's folder name (optionrl/apps/sweep.py): short, readable, unique per job and the
same each time the same sweep is issued. The CLI sweep itself (2 tiny jobs, re-issued with
``resume=auto``) is ``test_apps_cli.py::test_reissued_sweep_with_resume_auto_continues_every_job``.
"""

import pytest
from omegaconf import OmegaConf

from optionrl.apps.schema import ConfigError
from optionrl.apps.sweep import (
    EXCLUDE_KEYS,
    MAX_NAME,
    SUBDIR_RESOLVER,
    exclude_unswept_keys,
    job_dirname,
    swept_keys,
)


def test_keys_are_shortened_to_their_last_component_and_sorted():
    overrides = ["seed=1", "algo.n_options=3", "env.factory.env_name=CartPole-v1"]
    assert job_dirname(overrides) == "env_name=CartPole-v1,n_options=3,seed=1"
    assert job_dirname(overrides[::-1]) == job_dirname(overrides)  # command-line order


def test_keys_that_end_alike_keep_as_many_components_as_tell_them_apart():
    name = job_dirname(["algo.hidden=[16]", "algo.critic.hidden=[32,32]", "x.a.b.c=1", "y.b.c=2"])
    assert name == "a.b.c=1,algo.hidden=[16],critic.hidden=[32,32],y.b.c=2"
    assert job_dirname(["algo/network=mlp", "env.network=big"]) == (
        "algo.network=mlp,env.network=big"
    )


def test_prefixes_add_is_dropped_delete_is_kept():
    overrides = ["+env.factory.categorical_action_encoding=True", "++algo.lr=1e-4", "~env.tf"]
    assert job_dirname(overrides) == "categorical_action_encoding=True,lr=1e-4,~tf"
    assert job_dirname(["snake@env.factory.snake=lagged"]) == "snake=lagged"


def test_excluded_keys_stay_out_and_nothing_left_is_the_run_dir_itself():
    overrides = ["seed=1", "total_frames=64", "+logger=wandb", "experiment=tiny"]
    assert job_dirname(overrides, ["total_frames", "logger", "experiment"]) == "seed=1"
    assert job_dirname(overrides, ["seed", "total_frames", "logger", "experiment"]) == ""


def _hashed(name: str) -> tuple[str, str]:
    readable, digest = name.rsplit("-", 1)
    assert len(digest) == 8 and int(digest, 16) >= 0, name
    return readable, digest


def test_a_long_value_is_cut_and_ends_in_a_stable_hash_unique_per_job():
    long = [f"env.factory.goal=[{','.join(['1.25'] * 40)}]", "seed=1"]
    other = [f"env.factory.goal=[{','.join(['1.25'] * 40)}]", "seed=2"]
    name = job_dirname(long)
    assert len(name) == MAX_NAME and name.startswith("goal=[1.25,1.25")
    assert job_dirname(long) == name  # deterministic (no per-process hash seed)
    assert _hashed(job_dirname(other))[1] != _hashed(name)[1], "the seed is cut off: the hash"
    assert len(job_dirname(["seed=1", f"a={'x' * (MAX_NAME - 2)}"])) == MAX_NAME


def test_a_path_or_a_space_never_nests_or_breaks_the_folder():
    paths = ["env.factory.model=/data/snake.xml", "env.factory.model=/data_snake.xml"]
    names = [job_dirname([p]) for p in paths]
    assert all("/" not in n for n in names) and names[0] != names[1]
    assert _hashed(names[0])[0] == "model=_data_snake.xml"
    spaced = job_dirname(["algo.schedule={start: 0.1, end: 0.0}"])
    assert " " not in spaced and _hashed(spaced)[0] == "schedule=_start__0.1,_end__0.0_"


def test_two_overrides_of_one_key_collide_and_are_hashed_apart():
    name = job_dirname(["a.b=1", "+a.b=2"])
    assert _hashed(name)[0] == "a.b=1,a.b=2"
    assert name != job_dirname(["a.b=2", "+a.b=1"])


def test_the_keys_a_sweep_varies():
    overrides = [
        "experiment=tiny",
        "seed=0,1",
        "algo.lr=choice(1e-4)",  # a sweep of one value: a re-issued part of a sweep
        "algo.epochs=range(1,3)",
        "+env.factory.g=5.0,9.8",
        "algo.hidden=[16,16]",  # a list, not a sweep
        "algo.gamma=0.9,0.99",
        "algo.gamma=0.9",  # the last override of a key decides
    ]
    assert swept_keys(overrides) == {"seed", "algo.lr", "algo.epochs", "env.factory.g"}


def _sweep_config(task: list[str], params: dict | None = None):
    return OmegaConf.create(
        {
            "hydra": {
                "overrides": {"hydra": ["hydra.mode=MULTIRUN"], "task": task},
                "sweeper": {"params": params},
                "job": {"config": {"override_dirname": {"exclude_keys": ["run_dir", "resume"]}}},
            }
        }
    )


def test_the_sweep_passes_its_fixed_keys_on_to_every_job_as_a_hydra_override():
    config = _sweep_config(
        ["experiment=tiny", "seed=0,1", "+env.factory.g=5.0", "run_dir=r", "resume=auto"],
        params={"algo.lr": "1e-4,3e-4", "algo.epochs": "2"},
    )
    exclude_unswept_keys(config)
    added = config.hydra.overrides.hydra[-1]
    assert (
        added == f"{EXCLUDE_KEYS}=['run_dir','resume','algo.epochs','env.factory.g','experiment']"
    )
    job = ["experiment=tiny", "seed=1", "+env.factory.g=5.0", "run_dir=r", "resume=auto"]
    excluded = added.split("=", 1)[1].strip("[]").replace("'", "").split(",")
    assert job_dirname([*job, "algo.lr=3e-4", "algo.epochs=2"], excluded) == "lr=3e-4,seed=1"


def test_a_sweep_over_a_key_left_out_of_folder_names_is_refused_naming_the_key():
    config = _sweep_config(["seed=0,1", "resume=auto,null"])
    with pytest.raises(ConfigError, match=r"^resume varies across this sweep.*own run_dir"):
        exclude_unswept_keys(config)


def test_train_yaml_names_job_folders_by_the_resolver_over_the_jobs_overrides():
    from pathlib import Path

    train_yaml = OmegaConf.load(Path(__file__).resolve().parents[1] / "conf" / "train.yaml")
    subdir = OmegaConf.to_container(train_yaml.hydra.sweep)["subdir"]
    assert subdir == f"${{{SUBDIR_RESOLVER}:${{hydra.overrides.task}},${{{EXCLUDE_KEYS}}}}}"
