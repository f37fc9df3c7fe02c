"""``optionrl-eval checkpoint=PATH [scenario=NAME]``: deterministic evaluation -> metrics.json.

The env and algorithm configs come from the checkpoint; ``env_overrides`` (a mapping merged into
the checkpoint's env config, e.g. ``+env_overrides.num_envs=1``) changes the evaluation env.

Without a scenario the policy is rolled out on the checkpoint's env (mean episode return). A
scenario (``conf/scenario/<name>.yaml``) brings its own ``env_overrides`` and an ``evaluator``
(``_target_``) called as ``evaluator(env, policy, out_dir) -> metrics``; it writes its figures
next to ``metrics.json`` (default ``outputs/eval/<run>/<scenario>/``). The env's task state
(e.g. the curriculum level) is restored from the
checkpoint unless ``env_overrides`` replaced the env config by hand.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping
from pathlib import Path

import hydra
import torch
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from optionrl.apps.builders import build_algorithm, build_env, build_schedule, n_options_of
from optionrl.apps.checks import ensure_writable_file
from optionrl.apps.schema import ConfigError
from optionrl.apps.train import seed_everything
from optionrl.train.algorithms import check_env_matches
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.task_hooks import restore_task_state
from optionrl.train.trainer import evaluate


def default_output(checkpoint: Path, scenario: Mapping) -> Path:
    """``outputs/eval/<run>/<scenario>/metrics.json``: ``<run>`` is the checkpoint's name, or
    its run directory's for ``checkpoints/last.pt``; ``<scenario>`` the evaluator's class
    (``rollout`` without a scenario). Never next to the checkpoint (a shipped one sits in the
    repository)."""
    run = checkpoint.stem
    if checkpoint.parent.name == "checkpoints":
        run = f"{checkpoint.parent.parent.name}_{run}"
    name = str(scenario["evaluator"]["_target_"]).rsplit(".", 1)[-1] if scenario else "rollout"
    return Path("outputs") / "eval" / run / name / "metrics.json"


def check_scenario_env(scenario: Mapping, train_cfg: DictConfig, checkpoint: Path) -> None:
    """A scenario's ``requires_env`` (an env factory ``_target_``) must be the checkpoint's."""
    required = scenario.get("requires_env") if scenario else None
    trained_on = train_cfg.env.factory.get("_target_")
    if required and trained_on != required:
        raise ConfigError(
            f"scenario {scenario['evaluator']['_target_'].rsplit('.', 1)[-1]} needs the env "
            f"{required} (env=snake_goal), but checkpoint {checkpoint} was trained on "
            f"{trained_on}; evaluate it without scenario= (a rollout on its own env)"
        )


def run_eval(cfg: DictConfig) -> dict[str, float]:
    """Evaluate ``cfg.checkpoint`` deterministically; write and return the metrics."""
    path = Path(cfg.checkpoint)
    state = load_checkpoint(path, ("model", "config", "compat", "schedule", "env_task_state"))
    train_cfg = OmegaConf.create(state["config"])
    scenario = cfg.get("scenario") or {}
    check_scenario_env(scenario, train_cfg, path)
    output = ensure_writable_file(cfg.output or default_output(path, scenario), "output")
    overrides = cfg.get("env_overrides")
    for patch in (scenario.get("env_overrides"), overrides):
        if patch:
            train_cfg.env = OmegaConf.merge(train_cfg.env, patch)
    torch.set_num_threads(int(cfg.torch_threads))
    seed_everything(int(cfg.seed))
    env = build_env(train_cfg.env, n_options=n_options_of(train_cfg), seed=int(cfg.seed))
    compat = state["compat"]
    check_env_matches(
        env, compat["observation_shapes"], compat["action_shape"], compat["action_key"]
    )
    algorithm = build_algorithm(train_cfg, env)
    try:
        algorithm.model.load_state_dict(state["model"])
    except RuntimeError as err:
        raise CheckpointError(
            f"checkpoint {path}: the model weights do not fit the network built from its own "
            f"config ({err}); the file is incompatible with this optionrl version"
        ) from err
    schedule = build_schedule(train_cfg)
    schedule.load_state_dict(state["schedule"])
    if algorithm.agent is not None:
        schedule.apply(algorithm.agent)
    if not overrides:
        restore_task_state(env, state["env_task_state"])
    env.set_seed(int(cfg.seed))
    if scenario:
        evaluator = instantiate(scenario["evaluator"])
        metrics = dict(evaluator(env, algorithm.policy, output.parent))
    else:
        metrics = evaluate(
            env, algorithm.policy, max_steps=int(cfg.max_steps), min_episodes=int(cfg.episodes)
        )
    metrics |= {"frames": float(state["counters"]["frames"]), "stage": schedule.current.name}
    output.write_text(json.dumps(metrics, indent=2))
    env.close()
    return metrics


@hydra.main(config_path="pkg://optionrl.conf", config_name="eval", version_base="1.3")
def main(cfg: DictConfig) -> None:
    try:
        metrics = run_eval(cfg)
    except (ConfigError, CheckpointError) as err:  # bad input: the message says it all
        print(f"optionrl-eval: {err}", file=sys.stderr)
        sys.exit(1)
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
