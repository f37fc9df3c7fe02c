"""Where the time of a single-env Gymnasium MuJoCo run goes (``experiment=mujoco_<algo>``).

Run: ``python -m benchmarks.gym_step [--env HalfCheetah-v5] [--algos ppo ppoc] [--json]``.

The MuJoCo presets step one env at a time (2048 steps per batch, as PPO and cleanrl do), so the
fixed cost of every call is paid per frame. Per preset, on the calling thread's CPU clock
(``time.thread_time``: the steadier number on a shared machine), median over ``--rounds``
rounds of ``--steps`` calls, the parts taken in turn within each round:

- ``raw_step_us``: Gymnasium's own ``env.step`` (the physics, frame skip included);
- ``torchrl_step_us``: the same env behind TorchRL's ``GymEnv`` (``step_and_maybe_reset``);
- ``env_step_us``: the preset's env (``DoubleToFloat``, observation normalisation,
  ``StepCounter``, ``RewardSum``, reward scaling, and the option transforms for an option
  algorithm);
- ``policy_us``: the preset's acting policy on one step (sampling, no gradient);
- ``update_us``: one minibatch update of the preset's loss (forward, backward, gradient
  clipping, Adam) on a minibatch of ``algo.minibatch_size`` from a collected batch;
- with ``--compile``, ``policy_compiled_us`` and ``update_compiled_us``: the same two with the
  policy and the loss's forward and backward under ``torch.compile`` (what ``compile=true``
  compiles), interleaved with the eager ones in the same rounds, compilation excluded.

And derived: ``collect_frames_per_s`` = 1e6 / (env + policy), ``learn_s_per_batch`` = update x
epochs x batch / minibatch, ``frames_per_s_bound`` = the batch over collection plus learning,
``env_over_raw`` (what the env layers cost against the physics alone), and with ``--compile``
``frames_per_s_bound_compiled`` (the same bound with the compiled policy and update).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import torch
from torchrl.envs import GymEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl.apps.experiment import build_experiment
from optionrl.apps.train import compose_config
from optionrl.train.learner import loss_total
from optionrl.train.settings import enable_compile


def cpu_us_per_call(calls: dict[str, Callable[[], object]], steps: int, rounds: int) -> dict:
    """Median thread-CPU microseconds per call of each callable, taken in turn per round."""
    samples: dict[str, list[float]] = {name: [] for name in calls}
    for r in range(rounds):
        order = list(calls.items()) if r % 2 == 0 else list(calls.items())[::-1]
        for name, call in order:
            start = time.thread_time()
            for _ in range(steps):
                call()
            samples[name].append(1e6 * (time.thread_time() - start) / steps)
    return {name: statistics.median(values) for name, values in samples.items()}


def _stepper(env) -> Callable[[], object]:
    """One ``step_and_maybe_reset`` of ``env`` with a fixed random action per call."""
    state = {"td": env.reset()}
    action = env.action_spec.rand()

    def step() -> None:
        td = state["td"]
        td["action"] = action
        _, state["td"] = env.step_and_maybe_reset(td)

    return step


def _raw_stepper(env_name: str) -> Callable[[], object]:
    env = gym.make(env_name)
    env.reset(seed=0)
    action = env.action_space.sample()

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    return step


def measure(
    env_name: str, algo: str, steps: int, rounds: int, compiled: bool = False
) -> dict[str, Any]:
    """The numbers of the module docstring for ``experiment=mujoco_<algo>`` on ``env_name``."""
    cfg = compose_config(
        [
            f"experiment=mujoco_{algo}",
            f"env.factory.env_name={env_name}",
            "run_dir=/tmp/unused",
            "eval.every=0",
        ]
    )
    experiment = build_experiment(cfg, with_eval_env=False)
    env, algorithm = experiment.env, experiment.algorithm
    torchrl_env = GymEnv(env_name)
    try:
        with set_exploration_type(ExplorationType.RANDOM):
            with torch.no_grad():
                batch = env.rollout(cfg.collector.frames_per_batch, algorithm.policy)
                algorithm.advantage(batch)
            probe = batch[0].exclude("next").clone()
            parameters = [p for group in algorithm.param_groups for p in group["params"]]
            optimizer = torch.optim.Adam(algorithm.param_groups)
            minibatch = batch.reshape(-1)[: cfg.algo.minibatch_size]

            def act() -> None:
                with torch.no_grad():
                    algorithm.policy(probe.clone())

            def backward() -> None:
                loss_total(algorithm.loss(minibatch)).backward()

            def updater(step: Callable[[], None]) -> Callable[[], None]:
                def update() -> None:
                    optimizer.zero_grad(set_to_none=True)
                    step()
                    torch.nn.utils.clip_grad_norm_(parameters, cfg.algo.max_grad_norm)
                    optimizer.step()

                return update

            parts = {
                "raw_step_us": _raw_stepper(env_name),
                "torchrl_step_us": _stepper(torchrl_env),
                "env_step_us": _stepper(env),
                "policy_us": act,
            }
            updates = {"update_us": updater(backward)}
            if compiled:
                enable_compile()
                policy = torch.compile(algorithm.policy)

                def act_compiled() -> None:
                    with torch.no_grad():
                        policy(probe.clone())

                parts["policy_compiled_us"] = act_compiled
                updates["update_compiled_us"] = updater(torch.compile(backward))
                for warm_up in (act_compiled, updates["update_compiled_us"]):
                    warm_up()  # compiles
            out = cpu_us_per_call(parts, steps, rounds)
            out |= cpu_us_per_call(updates, max(1, steps // 10), rounds)
    finally:
        torchrl_env.close()
        experiment.close()
    frames = cfg.collector.frames_per_batch
    updates = cfg.algo.epochs * frames / cfg.algo.minibatch_size

    def bound(policy_us: float, update_us: float) -> float:
        collect_s = frames * (out["env_step_us"] + policy_us) / 1e6
        return frames / (collect_s + updates * update_us / 1e6)

    derived = {
        "env_over_raw": out["env_step_us"] / out["raw_step_us"],
        "collect_frames_per_s": 1e6 / (out["env_step_us"] + out["policy_us"]),
        "learn_s_per_batch": updates * out["update_us"] / 1e6,
        "frames_per_s_bound": bound(out["policy_us"], out["update_us"]),
    }
    if compiled:
        derived["frames_per_s_bound_compiled"] = bound(
            out["policy_compiled_us"], out["update_compiled_us"]
        )
    return out | derived


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="HalfCheetah-v5")
    parser.add_argument("--algos", nargs="+", default=["ppo", "ppoc"])
    parser.add_argument("--steps", type=int, default=500, help="calls per part per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument(
        "--compile", action="store_true", help="also time the policy and update compiled"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    result = {
        "env": args.env,
        "threads": 1,
        **{
            algo: measure(args.env, algo, args.steps, args.rounds, args.compile)
            for algo in args.algos
        },
    }
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for algo in args.algos:
            row = ", ".join(f"{k} {v:.1f}" for k, v in result[algo].items())
            print(f"{args.env} mujoco_{algo}: {row}")
    return result


if __name__ == "__main__":
    main()
