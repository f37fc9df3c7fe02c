"""``optionrl-eval checkpoint=... scenario=...`` wires a scenario's env overrides and evaluator."""

import json

from hydra import compose, initialize_config_module
from test_evaluation import make_tiny_checkpoint

from optionrl.apps.eval import run_eval


def test_moving_target_scenario_from_the_command_line_config(tmp_path, monkeypatch):
    ckpt = make_tiny_checkpoint(tmp_path)
    monkeypatch.chdir(tmp_path)
    with initialize_config_module(config_module="optionrl.conf", version_base="1.3"):
        cfg = compose(
            "eval",
            overrides=[
                f"checkpoint={ckpt}",
                "scenario=moving_target",
                "scenario.evaluator.steps=40",
            ],
        )
    metrics = run_eval(cfg)
    out = tmp_path / "outputs" / "eval" / f"{tmp_path.name}_last" / "MovingTarget"
    assert json.loads((out / "metrics.json").read_text()) == metrics
    assert metrics["frames"] == 128.0
    # the scenario's env overrides reached the env (2 snakes, DR off) and its evaluator ran
    assert any("error" in key for key in metrics), sorted(metrics)
    assert list(out.glob("*.png")), "the evaluator's figure is written next to metrics.json"
