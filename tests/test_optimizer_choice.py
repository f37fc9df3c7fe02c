"""The optimiser is a config choice (issue 34): ``algo.optimizer`` names a torch optimiser and its
hyperparameters; the default is the Adam every run had before; a bad choice fails before
training naming the key; a resume cannot change it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tiny_cli import TINY_OVERRIDES

from optionrl.apps.experiment import build_experiment
from optionrl.apps.options import with_option_count
from optionrl.apps.resume import RESUME_MAY_CHANGE, check_resume_config
from optionrl.apps.schema import ConfigError, check_ranges
from optionrl.apps.train import compose_config, run
from optionrl.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from optionrl.train.learner import Learner
from optionrl.train.settings import OptimizerSettings

TINY = ["experiment=tiny", "eval.every=0"]


def _groups() -> list[dict]:
    """Two param groups at their own learning rates, as an algorithm's (critic at its own)."""
    return [
        {"params": [torch.nn.Parameter(torch.ones(3))], "lr": 0.1},
        {"params": [torch.nn.Parameter(torch.ones(2))], "lr": 0.01},
    ]


def test_the_default_is_the_adam_every_run_had():
    groups = _groups()
    ours = OptimizerSettings().build(groups)
    before = torch.optim.Adam(_groups(), foreach=True)
    assert type(ours) is torch.optim.Adam
    assert ours.defaults == before.defaults
    assert [{k: v for k, v in g.items() if k != "params"} for g in ours.param_groups] == [
        {k: v for k, v in g.items() if k != "params"} for g in before.param_groups
    ]


@pytest.mark.parametrize(
    ("settings", "optimizer_class", "expected"),
    [
        (
            OptimizerSettings("adam", betas=(0.8, 0.9), eps=1e-6, weight_decay=0.1),
            torch.optim.Adam,
            {"betas": (0.8, 0.9), "eps": 1e-6, "weight_decay": 0.1},
        ),
        (
            OptimizerSettings("adamw", betas=(0.5, 0.99), weight_decay=0.05),
            torch.optim.AdamW,
            {"betas": (0.5, 0.99), "eps": 1e-8, "weight_decay": 0.05},
        ),
        (
            OptimizerSettings("sgd", momentum=0.9, weight_decay=1e-3),
            torch.optim.SGD,
            {"momentum": 0.9, "weight_decay": 1e-3},
        ),
    ],
    ids=["adam", "adamw", "sgd"],
)
def test_each_choice_builds_its_optimiser_on_the_groups(settings, optimizer_class, expected):
    """The named class, the given hyperparameters in every group, each group's own lr and
    parameters kept."""
    groups = _groups()
    optimizer = settings.build(groups)
    assert type(optimizer) is optimizer_class
    assert [g["lr"] for g in optimizer.param_groups] == [0.1, 0.01]
    for group, given in zip(optimizer.param_groups, groups, strict=True):
        assert group["params"] == given["params"]
        assert {k: group[k] for k in expected} == expected
        assert group["foreach"] is True


def test_sgd_with_momentum_takes_the_heavy_ball_step():
    """Two steps on ``loss = |p|^2 / 2`` (gradient p) against the formula: g = grad + wd p,
    b = mu b + g (b = g at the first step), p <- p - lr b."""
    lr, mu, wd = 0.1, 0.9, 0.01
    p = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
    optimizer = OptimizerSettings("sgd", momentum=mu, weight_decay=wd).build(
        [{"params": [p], "lr": lr}]
    )
    expected, buffer = p.detach().clone(), None
    for _ in range(2):
        optimizer.zero_grad()
        (p.square().sum() / 2).backward()
        g = expected + wd * expected
        buffer = g if buffer is None else mu * buffer + g
        expected = expected - lr * buffer
        optimizer.step()
        torch.testing.assert_close(p.detach(), expected)


def test_the_learner_uses_the_configured_optimiser_on_the_algorithms_groups():
    cfg = with_option_count(
        compose_config(
            [
                *TINY,
                "algo.termination_lr=1e-5",
                "algo.optimizer.name=sgd",
                "algo.optimizer.momentum=0.5",
            ]
        )
    )
    experiment = build_experiment(cfg, with_eval_env=False)
    try:
        algorithm = experiment.algorithm
        optimizer = Learner(algorithm, experiment.settings).optimizer
    finally:
        experiment.close()
    assert type(optimizer) is torch.optim.SGD
    assert len(optimizer.param_groups) == len(algorithm.param_groups) == 3
    for group, part in zip(optimizer.param_groups, algorithm.param_groups, strict=True):
        assert group["params"] == part["params"] and group["lr"] == part["lr"]
        assert group["momentum"] == 0.5
    assert [g["lr"] for g in optimizer.param_groups] == [3e-4, 1e-5, 5e-4]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo.optimizer.name=rmsprop"], r"algo\.optimizer\.name must be one of adam, adamw, sgd"),
        (["algo.optimizer.eps=0"], r"algo\.optimizer\.eps must be a finite number > 0"),
        (["algo.optimizer.betas=[0.9]"], r"algo\.optimizer\.betas must be two numbers in \[0, 1\)"),
        (["algo.optimizer.betas=[0.9,1.0]"], r"algo\.optimizer\.betas must be two numbers"),
        (["algo.optimizer.weight_decay=-1"], r"algo\.optimizer\.weight_decay must be >= 0"),
        (
            ["algo.optimizer.name=sgd", "algo.optimizer.betas=[0.9,0.99]"],
            r"algo\.optimizer\.betas=\(0\.9, 0\.99\) is not a hyperparameter of "
            r"algo\.optimizer\.name=sgd \(it takes momentum, weight_decay\)",
        ),
        (
            ["algo.optimizer.momentum=0.9"],
            r"algo\.optimizer\.momentum=0\.9 is not a hyperparameter of algo\.optimizer\.name=adam",
        ),
    ],
)
def test_a_bad_choice_fails_before_training_naming_the_key(tmp_path, overrides, message):
    cfg = compose_config([*TINY, f"run_dir={tmp_path / 'run'}", *overrides])
    with pytest.raises(ConfigError, match=message):
        check_ranges(cfg)
    with pytest.raises(ConfigError, match=message):
        run(cfg)
    assert not (tmp_path / "run").exists()  # refused before the run dir, env or networks


def test_a_mistyped_value_fails_at_compose_time_naming_the_key():
    with pytest.raises(Exception, match=r"algo\.optimizer\.eps"):
        compose_config([*TINY, "algo.optimizer.eps=abc"])


def start(run_dir: Path, *overrides: str) -> dict[str, float]:
    """What ``optionrl-train`` does with this command line (composed config + its overrides)."""
    args = [*TINY, f"run_dir={run_dir}", *overrides]
    return run(compose_config(args), overrides=args)


def test_a_resume_restores_the_optimiser_and_refuses_another(tmp_path):
    assert not any("algo.optimizer".startswith(key) for key in RESUME_MAY_CHANGE)
    start(tmp_path, "algo.optimizer.name=sgd", "algo.optimizer.momentum=0.9")
    last = tmp_path / "checkpoints" / "last.pt"
    refusals = {
        ("algo.optimizer.name=adamw",): r"algo\.optimizer\.name: saved 'sgd', requested 'adamw'",
        ("algo.optimizer.name=sgd", "algo.optimizer.momentum=0.5"): (
            r"algo\.optimizer\.momentum: saved 0\.9, requested 0\.5"
        ),
    }
    for change, message in refusals.items():
        with pytest.raises(CheckpointError, match=message):
            start(tmp_path, "resume=auto", "total_frames=256", *change)
    assert load_checkpoint(last)["counters"]["frames"] == 128
    start(tmp_path, "resume=auto", "total_frames=256")  # the saved optimiser, its state loaded
    state = load_checkpoint(last)
    assert state["counters"]["frames"] == 256
    assert state["config"]["algo"]["optimizer"]["name"] == "sgd"
    groups, buffers = state["optimizer"]["param_groups"], state["optimizer"]["state"]
    assert {g["momentum"] for g in groups} == {0.9}
    assert buffers and all("momentum_buffer" in s for s in buffers.values())


def test_a_run_saved_before_the_key_resumes_on_adam_only(tmp_path):
    """A checkpoint whose config has no ``algo.optimizer`` was trained with Adam: it resumes
    with today's default and refuses another optimiser."""
    start(tmp_path)
    last = tmp_path / "checkpoints" / "last.pt"
    state = load_checkpoint(last)
    del state["config"]["algo"]["optimizer"]
    save_checkpoint(last, state)
    start(tmp_path, "resume=auto", "total_frames=256")
    assert load_checkpoint(last)["counters"]["frames"] == 256
    saved = {"algo": {"lr": 0.1}}
    with pytest.raises(CheckpointError, match=r"algo\.optimizer\.name: saved <absent>"):
        check_resume_config(saved, {"algo": {"lr": 0.1, "optimizer": {"name": "sgd"}}}, "old.pt")


def test_optionrl_train_with_adamw(tmp_path):
    """The command a user types: a tiny run on AdamW whose checkpoint holds AdamW's state."""
    cmd = [
        str(Path(sys.executable).with_name("optionrl-train")),
        "experiment=tiny",
        *TINY_OVERRIDES,
        "algo.optimizer.name=adamw",
        "algo.optimizer.weight_decay=0.05",
        f"run_dir={tmp_path}",
    ]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    state = load_checkpoint(tmp_path / "checkpoints" / "last.pt")
    assert state["counters"]["frames"] == 128
    groups = state["optimizer"]["param_groups"]
    assert {(g["weight_decay"], g["decoupled_weight_decay"]) for g in groups} == {(0.05, True)}
