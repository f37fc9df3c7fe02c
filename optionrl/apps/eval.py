"""``optionrl-eval checkpoint=PATH [scenario=NAME]``: deterministic evaluation -> metrics.json.

The env and algorithm configs come from the checkpoint; ``env_overrides`` (a mapping merged into
the checkpoint's env config, e.g. ``+env_overrides.num_envs=1``) changes the evaluation env.

Without a scenario the policy is rolled out on the checkpoint's env (mean episode return, and for
an option agent its option behaviour: usage, termination and switch rates, duration and run
length of the options); ``exploration=random`` samples every distribution instead of taking its
mode (the behaviour of the policy as it was trained). Either way the env's observation and reward
statistics are the checkpoint's and stay frozen: an evaluation never moves them. A
scenario (``conf/scenario/<name>.yaml``) brings its own ``env_overrides`` and an ``evaluator``
(``_target_``) called as ``evaluator(env, policy, out_dir) -> metrics``; it writes its figures
next to ``metrics.json`` (default ``outputs/eval/<run>/<scenario>/``). The env's task state
(e.g. the curriculum level) is restored from the checkpoint unless ``env_overrides`` replaced
the env config by hand. ``video=true`` adds ``video.mp4`` there (:mod:`optionrl.train.video`).

The checkpoint's config is built only if every callable it names is trusted
(:mod:`optionrl.apps.trust`): ``trusted_targets=[pkg.make_env]`` adds your own, and
``trust_checkpoint=true`` trusts the whole file (one you made yourself).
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
from torchrl.envs import ExplorationType

from optionrl.apps.checks import ensure_writable_file
from optionrl.apps.experiment import CHECKPOINT_POLICY_SECTIONS, experiment_from_state
from optionrl.apps.schema import ConfigError
from optionrl.apps.train import seed_everything
from optionrl.train.checkpoint import CheckpointError, load_checkpoint
from optionrl.train.evaluation import evaluate
from optionrl.train.video import record_video


def default_output(checkpoint: Path, scenario: Mapping) -> Path:
    """``outputs/eval/<run>/<Evaluator>/metrics.json``: ``<run>`` is the checkpoint's name,
    after its run directory's for a file in ``checkpoints/`` (``ppoc_last``); ``<Evaluator>``
    the scenario's evaluator class (``rollout`` without a scenario). Never next to the
    checkpoint (a shipped one sits in the repository)."""
    run = checkpoint.stem
    if checkpoint.parent.name == "checkpoints":
        run = f"{checkpoint.parent.parent.name}_{run}"
    name = str(scenario["evaluator"]["_target_"]).rsplit(".", 1)[-1] if scenario else "rollout"
    return Path("outputs") / "eval" / run / name / "metrics.json"


def check_scenario_env(scenario: Mapping, train_cfg: Mapping, checkpoint: Path) -> None:
    """A scenario's ``requires_env`` (an env factory ``_target_``) must be the checkpoint's
    (``train_cfg``: its saved config, a plain mapping)."""
    required = scenario.get("requires_env") if scenario else None
    trained_on = train_cfg["env"]["factory"].get("_target_")
    if required and trained_on != required:
        raise ConfigError(
            f"scenario {scenario['evaluator']['_target_'].rsplit('.', 1)[-1]} needs the env "
            f"{required} (env=snake_goal), but checkpoint {checkpoint} was trained on "
            f"{trained_on}; evaluate it without scenario= (a rollout on its own env)"
        )


EXPLORATION = {"deterministic": ExplorationType.DETERMINISTIC, "random": ExplorationType.RANDOM}


def exploration_type(name: str) -> ExplorationType:
    """The TorchRL exploration type named by ``exploration=``."""
    if name not in EXPLORATION:
        raise ConfigError(
            f"exploration={name!r} is not one of {sorted(EXPLORATION)}: deterministic takes the "
            "mode of every distribution, random samples them"
        )
    return EXPLORATION[name]


def run_eval(cfg: DictConfig) -> dict[str, float]:
    """Evaluate ``cfg.checkpoint`` (under ``cfg.exploration``); write and return the metrics."""
    exploration = exploration_type(str(cfg.exploration))
    scenario = cfg.get("scenario") or {}
    if scenario and exploration is not ExplorationType.DETERMINISTIC:
        raise ConfigError(
            f"exploration={cfg.exploration} applies to the rollout without a scenario; a "
            "scenario's evaluator runs the deterministic policy: drop exploration= or scenario="
        )
    path = Path(cfg.checkpoint)
    state = load_checkpoint(path, CHECKPOINT_POLICY_SECTIONS)
    check_scenario_env(scenario, state["config"], path)
    output = ensure_writable_file(cfg.output or default_output(path, scenario), "output")
    overrides = cfg.get("env_overrides")
    env_overrides = OmegaConf.merge(scenario.get("env_overrides") or {}, overrides or {})
    torch.set_num_threads(int(cfg.torch_threads))
    seed_everything(int(cfg.seed))
    experiment, _ = experiment_from_state(
        state,
        path,
        env_overrides,
        seed=int(cfg.seed),
        restore_task=not overrides,
        trusted_targets=list(cfg.trusted_targets),
        trust_checkpoint=bool(cfg.trust_checkpoint),
    )
    policy = experiment.algorithm.policy
    try:
        if scenario:
            metrics = dict(
                instantiate(scenario["evaluator"])(experiment.env, policy, output.parent)
            )
        else:
            metrics = evaluate(
                experiment.env,
                policy,
                max_steps=int(cfg.max_steps),
                episodes=int(cfg.episodes),
                n_options=experiment.algorithm.n_options,
                exploration=exploration,
            )
        if cfg.video:
            video = record_video(
                experiment.env,
                policy,
                output.parent / "video.mp4",
                steps=int(cfg.video_steps),
                fps=int(cfg.video_fps),
            )
            metrics["video"] = str(video)
    finally:
        experiment.close()
    stage = experiment.schedule.current.name
    metrics |= {
        "frames": float(state["counters"]["frames"]),
        "stage": stage,
        "exploration": str(cfg.exploration),
    }
    output.write_text(json.dumps(metrics, indent=2))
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
