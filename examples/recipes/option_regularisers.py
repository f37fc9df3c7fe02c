"""Recipe: the deliberation cost and the other option regularisers, from Python and from the CLI.

Against options that collapse (one option does everything) or dither (a new option every step),
optionrl has these switches, each off by default (docs/training.md, "Algorithms", the
regularisers' table; docs/option_health.md), in Python and on the command line:

- Harb et al. 2018's deliberation cost c in the return: ``make_value_estimator(
  deliberation_cost=c)``; ``algo.deliberation_cost=c``;
- the termination head's own learning rate: an Adam group of
  ``agent.parameters_of("termination")``; ``algo.termination_lr=lr``;
- any float loss coefficient on a linear schedule: a ``LinearSchedule`` set on the loss before
  each update; ``algo.coefficient_schedule={name: {start: a, end: b, frames: n}}``;
- optionrl's usage balance: ``PPOCLoss(option_balance_coeff=c)``;
  ``+algo.loss.option_balance_coeff=c``;
- DEOC's diversity bonus (Kamat & Precup 2020): ``make_value_estimator(diversity_bonus=eta)``;
  ``algo.diversity_bonus=eta``;
- TDEOC's diversity termination: ``PPOCLoss(termination_objective="diversity")``;
  ``+algo.loss.termination_objective=diversity``.

This script switches all of them on at once, trains PPOC on ``own_env.FollowCue`` with them from
Python, then runs ``optionrl-train experiment=tiny`` (Four Rooms) with the same values from the
command line and shows that both paths built the same settings. (All at once is a demonstration,
not a recommendation: the option-health study compares them one at a time.)

    python examples/recipes/option_regularisers.py [--quick]
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Sequence
from typing import Any

import torch
from _loop import option_env, train_ppoc
from own_env import EPISODE_STEPS, FollowCue

from optionrl import OptionAgent, PPOCLoss, build_option_agent
from optionrl.apps.experiment import build_experiment
from optionrl.apps.options import with_option_count
from optionrl.apps.train import compose_config, run
from optionrl.objectives.base import OptionLossBase
from optionrl.train.coefficients import LinearSchedule

N_OPTIONS = 2
LR, TERMINATION_LR = 3e-3, 3e-4
DELIBERATION_COST, DIVERSITY_BONUS, OPTION_BALANCE = 0.05, 0.1, 0.1
#: a strong entropy on pi_Omega early, decayed linearly (frames: set by main from the budget)
ENTROPY_START, ENTROPY_END = 0.1, 0.01


def cli_overrides(schedule_frames: int) -> list[str]:
    """The command-line form of every regulariser, with this script's values."""
    schedule = (
        f"{{option_entropy_coeff: {{start: {ENTROPY_START}, end: {ENTROPY_END}, "
        f"frames: {schedule_frames}}}}}"
    )
    return [
        f"algo.deliberation_cost={DELIBERATION_COST}",
        f"algo.termination_lr={TERMINATION_LR}",
        f"algo.coefficient_schedule={schedule}",
        f"+algo.loss.option_balance_coeff={OPTION_BALANCE}",
        f"algo.diversity_bonus={DIVERSITY_BONUS}",
        "+algo.loss.termination_objective=diversity",
    ]


def regularised_loss(agent: OptionAgent) -> PPOCLoss:
    """PPOC with the usage balance, TDEOC's termination, the deliberation cost and DEOC's
    bonus switched on."""
    loss = PPOCLoss(agent, option_balance_coeff=OPTION_BALANCE, termination_objective="diversity")
    loss.make_value_estimator(
        gamma=0.9, lmbda=0.95, deliberation_cost=DELIBERATION_COST, diversity_bonus=DIVERSITY_BONUS
    )
    return loss


def param_groups(agent: OptionAgent) -> list[dict[str, Any]]:
    """Adam's groups: the termination head at its own rate, everything else at ``LR``."""
    termination = list(agent.parameters_of("termination"))
    taken = {id(p) for p in termination}
    others = [p for p in agent.parameters() if id(p) not in taken]
    return [{"params": others, "lr": LR}, {"params": termination, "lr": TERMINATION_LR}]


def settings(
    loss: OptionLossBase, groups: Sequence[dict[str, Any]], agent: OptionAgent
) -> dict[str, Any]:
    """The regularisers as a loss, its estimator and an optimiser's groups hold them."""
    termination = {id(p) for p in agent.parameters_of("termination")}
    (termination_lr,) = {g["lr"] for g in groups if {id(p) for p in g["params"]} == termination}
    return {
        "deliberation_cost": loss.value_estimator.deliberation_cost,
        "diversity_bonus": loss.value_estimator.diversity_bonus,
        "option_balance_coeff": loss.option_balance_coeff,
        "termination_objective": loss.termination_objective,
        "termination_lr": termination_lr,
    }


def from_python(batches: int, frames_per_batch: int = 256) -> dict[str, Any]:
    """Train on ``FollowCue`` with every regulariser on; the settings and per-batch records."""
    env = option_env(FollowCue(), N_OPTIONS, EPISODE_STEPS, seed=0)
    agent = build_option_agent(
        env.observation_spec, env.action_spec_unbatched, N_OPTIONS, hidden=(32,)
    )
    loss = regularised_loss(agent)
    groups = param_groups(agent)
    schedule = LinearSchedule(ENTROPY_START, ENTROPY_END, frames=batches * frames_per_batch // 2)

    def set_coefficient(index: int, batch: Any) -> None:  # what the trainer does per update
        loss.option_entropy_coeff = schedule.value(index * frames_per_batch)

    records = train_ppoc(
        env,
        agent,
        loss,
        batches=batches,
        frames_per_batch=frames_per_batch,
        param_groups=groups,
        on_batch=set_coefficient,
    )
    with torch.no_grad():  # a fresh episode, as a Collector gathers it
        episode = loss.value_estimator(env.rollout(EPISODE_STEPS, agent.executor))
    terms = loss(episode)
    return {
        "settings": {**settings(loss, groups, agent), "schedule": schedule},
        "records": records,
        "terms": {k: v.item() for k, v in terms.items() if v.numel() == 1},
    }


def from_cli(run_dir: str, schedule_frames: int) -> dict[str, Any]:
    """``optionrl-train experiment=tiny`` with every regulariser on: the settings it builds and
    the run's last metrics."""
    overrides = [
        "experiment=tiny",
        *cli_overrides(schedule_frames),
        "eval.every=0",
        f"run_dir={run_dir}",
    ]
    print("optionrl-train " + " ".join(f"'{o}'" if "{" in o else o for o in overrides))
    cfg = compose_config(overrides)
    experiment = build_experiment(with_option_count(cfg), with_eval_env=False)
    algorithm = experiment.algorithm
    built = {
        **settings(algorithm.loss, algorithm.param_groups, algorithm.agent),
        "schedule": algorithm.coefficient_schedules["option_entropy_coeff"],
    }
    experiment.close()
    return {"settings": built, "metrics": run(cfg)}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Both paths; print the regularisers' loss terms and what each path built."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 batches instead of 8")
    parser.add_argument("--out", help="the CLI run's run_dir (default: a temporary one)")
    args = parser.parse_args(argv)
    batches = 3 if args.quick else 8
    python = from_python(batches)
    terms = python["terms"]
    print(
        f"Python: reward/step {python['records'][0]['reward']:.2f} -> "
        f"{python['records'][-1]['reward']:.2f}; loss_option_balance "
        f"{terms['loss_option_balance']:.4f}, option_diversity {terms['option_diversity']:.3f}"
    )
    schedule_frames = python["settings"]["schedule"].frames
    with tempfile.TemporaryDirectory() as tmp:
        cli = from_cli(args.out or tmp, schedule_frames)
    metrics = cli["metrics"]
    print(
        f"CLI: loss_option_balance {metrics['train/loss_option_balance']:.4f}, option_diversity "
        f"{metrics['train/option_diversity']:.3f}, option_entropy_coeff "
        f"{metrics['coeff/option_entropy_coeff']:.3f} at the end of its schedule"
    )
    print(f"the same as Python's: {cli['settings'] == python['settings']}")
    return {"python": python, "cli": cli}


if __name__ == "__main__":
    main()
