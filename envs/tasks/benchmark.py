"""Benchmark of the snake goal env: control-step throughput and an untrained-policy baseline.

    python -m optionrl_envs.tasks.benchmark                # throughput for B = 1, 4, 8
    python -m optionrl_envs.tasks.benchmark --baseline 24576 --curriculum quick --num-envs 8
    python -m optionrl_envs.tasks.benchmark --loop snake_ppoc --num-envs 8   # training loop vs env
    python -m optionrl_envs.tasks.benchmark --steer 2 --levels 0 3 6 --curriculum paper --steps 600

``--baseline N`` rolls N frames with uniformly random actions and K_f drawn from {0.5, 0.75, 1.0}
and prints the curriculum level and task counts reached and the
return per ``--max-steps`` steps, so a training curve can be compared against what no learning
achieves.

``--steer GAIN`` runs the hand-written controller ``a_i = GAIN * theta_g`` on every link with
K_f = 1 (no learning; Table II DR on, ``--nominal`` for the nominal snake) at each of
``--levels`` and prints its success rate: how well posed the task is, and what a learned policy
must beat. With ``--num-envs 16 --steps 600`` on the paper curriculum: nominal snake, GAIN 2:
96%, 92%, 87% at levels 0, 3, 6; with DR, GAIN 1: 84% and 58% at levels 0 and 6, GAIN 2: 53%,
48%, 45% (stronger bias saturates the randomised snakes' turns).

``--loop EXPERIMENT`` times ``--iterations`` iterations of that training experiment (collect ->
OptionGAE -> epochs of minibatches, no evaluation) at ``B = --num-envs`` and, in the same
process right after, the env alone at the same ``B``; it prints both rates and their ratio (the
share of the loop's wall time spent simulating; the rest is inference, GAE and the updates).
"""

from __future__ import annotations

import argparse
import time

import torch

from optionrl_envs.tasks.evaluation import goal_env
from optionrl_envs.tasks.snake_goal import load_curriculum, make_snake_goal_env

KF_OPTIONS = torch.tensor([0.5, 0.75, 1.0])


def _random_action(env, generator: torch.Generator):
    td = env.full_action_spec.rand()
    b = env.batch_size[0]
    td["kf"] = KF_OPTIONS[torch.randint(len(KF_OPTIONS), (b,), generator=generator)]
    return td


def throughput(num_envs: int, steps: int, curriculum: str) -> float:
    """Snake control steps per second (B snakes x steps / wall time) with random actions."""
    env = make_snake_goal_env(num_envs, load_curriculum(curriculum), max_steps=10**6, seed=0)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    td.update(_random_action(env, gen))
    env.step(td)
    start = time.perf_counter()
    for _ in range(steps):
        td.update(_random_action(env, gen))
        env.step(td)
    return num_envs * steps / (time.perf_counter() - start)


def baseline(frames: int, num_envs: int, curriculum: str, max_steps: int) -> dict[str, float]:
    """Task metrics after ``frames`` frames of random actions (DR on, as in the quick run), and
    the mean reward per step times ``max_steps`` (comparable to the trainer's episode_return)."""
    env = make_snake_goal_env(
        num_envs,
        load_curriculum(curriculum),
        domain_randomization={"enabled": True},
        max_steps=max_steps,
        seed=0,
    )
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    total_reward = 0.0
    for _ in range(frames // num_envs):
        td.update(_random_action(env, gen))
        out, td = env.step_and_maybe_reset(td)
        total_reward += out["next", "reward"].sum().item()
    per_step = total_reward / (frames // num_envs * num_envs)
    return env.base_env.metrics() | {"episode_return": per_step * max_steps}


def steering_controller(
    gain: float,
    levels: list[int],
    steps: int,
    num_envs: int,
    curriculum: str,
    randomize: bool = True,
) -> dict[int, float]:
    """Success rate per held curriculum level of ``a_i = gain * theta_g`` on every link with
    K_f = 1 (``theta_g`` > 0: the goal is to the left of the motion), Table II DR if
    ``randomize``."""
    env = make_snake_goal_env(
        num_envs,
        load_curriculum(curriculum),
        domain_randomization={"enabled": randomize},
        max_steps=10**6,
        seed=0,
    )
    task, n_links = goal_env(env).task, env.full_action_spec["action"].shape[-1]
    rates = {}
    for level in levels:
        with task.tracking.hold_level(level):
            before = dict(task.tracking.counts)
            td = env.reset()
            for _ in range(steps):
                theta_g = td["goal_state"][:, 2:3]
                td["action"] = (gain * theta_g).expand(num_envs, n_links)
                td["kf"] = torch.ones(num_envs)
                td = env.step(td)["next"]
            counts = {k: n - before[k] for k, n in task.tracking.counts.items()}
        rates[level] = counts["reached"] / max(sum(counts.values()), 1)
    return rates


def loop_and_env(
    experiment: str, num_envs: int, iterations: int, steps: int, curriculum: str
) -> dict[str, float]:
    """Frames/s of ``iterations`` training iterations of ``experiment`` with ``num_envs`` envs,
    then of the snake goal env alone at the same batch size (``steps`` control steps)."""
    from optionrl.apps.train import compose_config  # the trainer is only needed here
    from optionrl.train.benchmark import frames_per_second

    per_batch = compose_config([f"experiment={experiment}"]).collector.frames_per_batch
    loop = frames_per_second(
        experiment, iterations * int(per_batch), threads=1, overrides=[f"env.num_envs={num_envs}"]
    )
    return {"loop": loop, "env": throughput(num_envs, steps, curriculum)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100, help="control steps per batch size")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--curriculum", default="quick")
    parser.add_argument("--baseline", type=int, default=0, help="frames of the random baseline")
    parser.add_argument("--max-steps", type=int, default=500)
    parser.add_argument("--loop", metavar="EXPERIMENT", help="time this training experiment")
    parser.add_argument("--iterations", type=int, default=5, help="training iterations (--loop)")
    parser.add_argument("--steer", type=float, metavar="GAIN", help="run a = GAIN * theta_g")
    parser.add_argument("--levels", type=int, nargs="+", default=[0], help="levels (--steer)")
    parser.add_argument("--nominal", action="store_true", help="DR off (--steer)")
    args = parser.parse_args()
    if args.steer is not None:
        rates = steering_controller(
            args.steer, args.levels, args.steps, args.num_envs[0], args.curriculum, not args.nominal
        )
        print(" ".join(f"level {k}: success {v:.2f}" for k, v in rates.items()))
        return
    if args.loop:
        b = args.num_envs[0]
        rates = loop_and_env(args.loop, b, args.iterations, args.steps, args.curriculum)
        print(f"B={b}: training loop {rates['loop']:.0f} frames/s, env alone ", end="")
        print(f"{rates['env']:.0f} frames/s, loop/env {rates['loop'] / rates['env']:.2f}")
        return
    if args.baseline:
        metrics = baseline(args.baseline, args.num_envs[0], args.curriculum, args.max_steps)
        keys = ("task_level", "task_count", "task_reached", "task_starved", "task_missed")
        print(" ".join(f"{k}={metrics[k]:.0f}" for k in keys), end=" ")
        print(f"episode_return={metrics['episode_return']:.1f}")
        return
    for b in args.num_envs:
        rate = throughput(b, args.steps, args.curriculum)
        print(f"B={b}: {rate:.0f} snake control steps/s ({1e3 / rate:.2f} ms per snake step)")


if __name__ == "__main__":
    main()
