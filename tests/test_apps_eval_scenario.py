"""``optionrl-eval checkpoint=... scenario=...`` wires a scenario's env overrides and evaluator."""

import json

from hydra import compose, initialize_config_module

from optionrl.apps.eval import run_eval
from optionrl.apps.train import compose_config, run

TINY = [
    "experiment=snake_quick",
    "env.num_envs=2",
    "env.factory.max_steps=64",
    "algo.hidden=[16,16]",
    "algo.epochs=1",
    "algo.minibatch_size=64",
    "collector.frames_per_batch=128",
    "total_frames=128",
]


def test_moving_target_scenario_from_the_command_line_config(tmp_path):
    run(compose_config([*TINY, f"run_dir={tmp_path}"]))
    ckpt = tmp_path / "checkpoints" / "last.pt"
    with initialize_config_module(config_module="conf", version_base="1.3"):
        cfg = compose(
            "eval",
            overrides=[
                f"checkpoint={ckpt}",
                "scenario=moving_target",
                "scenario.evaluator.steps=40",
            ],
        )
    metrics = run_eval(cfg)
    out = tmp_path / "checkpoints" / "eval_MovingTarget"
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert metrics["frames"] == 128.0
    # the scenario's env overrides reached the env (2 snakes, DR off) and its evaluator ran
    assert any("error" in key for key in metrics), sorted(metrics)
    assert list(out.glob("*.png")), "the evaluator's figure is written next to metrics.json"
