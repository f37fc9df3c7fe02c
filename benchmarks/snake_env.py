"""Env throughput benchmark: ``python -m benchmarks.snake_env [--snake paper_kf] [--threads N]
[--json] [--quick]`` prints a table, and with ``--json`` one JSON object as its last line.

Keys (control steps per second, one control step = ``config.n_substeps`` physics steps), on the
``--snake`` preset (default ``paper_kf``, the configs' default snake):

- ``raw_bound``: bare ``mujoco.mj_step(m, d, nstep=substeps)`` on the same model, one core.
- ``raw_bound_all_cores``: the same in ``--threads`` threads at once (default: every core),
  each with its own model and data, summed (``mj_step`` releases the GIL): what the cores can
  simulate at most.
- ``batched``: {B: steps/s summed over snakes} for :class:`SnakeEnv` with B snakes, B in
  {1, 4, 16, 64}, single-threaded physics.
- ``batched_all_cores``: the same with the physics of the batch split over ``--threads``
  threads (``SnakeEnv(n_threads=...)``, ``env.factory.physics_threads``).
- ``physics_bound`` / ``physics_bound_all_cores``: {B: steps/s} of the same runs counted over
  the wall time spent inside the physics call alone (``SnakeSim.step_physics``, the
  ``mj_step`` calls of the batch): the rate the env would reach if everything around MuJoCo
  (CPG, sensors, tensors) were free. It is timed in the very run it bounds, so it steps the same
  moving snakes: the raw bound's still snake under constant pressure has fewer changing
  contacts and steps faster than any gait.
- ``dm_control_wrapper``: TorchRL ``DMControlWrapper`` around the dm_control face in a
  ``SerialEnv`` (one snake).
- ``ratios``: per B, ``batched_vs_raw_bound`` and ``batched_all_cores_vs_raw_bound_all_cores``
  (the share of the still-snake bound the env reaches at the same number of cores),
  ``batched_vs_physics_bound`` and ``batched_all_cores_vs_physics_bound_all_cores`` (the share
  of its own physics time, i.e. the overhead around MuJoCo; the scale issue's target is >= 0.9),
  and both batched rates against ``dm_control_wrapper``.

All numbers are wall-clock; ``load_average_1min_at_start`` records how busy the machine was
(other processes competing for the cores lower every number, threads most).
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time

import mujoco
import numpy as np
import torch

from optionrl_envs.snake.config import PRESETS, SnakeConfig
from optionrl_envs.snake.model import SnakeLayout, build_model
from optionrl_envs.snake.suite import load
from optionrl_envs.snake.torchrl_env import SnakeEnv


def raw_bound(config: SnakeConfig, n_steps: int) -> float:
    """Control steps/s of bare mj_step(nstep=substeps) with a constant mid-range pressure."""
    model = build_model(config)
    data = mujoco.MjData(model)
    data.ctrl[SnakeLayout.from_model(model, config).chamber_ctrl[0::2]] = config.max_pressure / 2
    nstep = config.n_substeps
    mujoco.mj_step(model, data, nstep)
    start = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data, nstep)
    return n_steps / (time.perf_counter() - start)


def raw_bound_all_cores(config: SnakeConfig, n_steps: int, n_threads: int) -> float:
    """Summed control steps/s of :func:`raw_bound`'s loop in ``n_threads`` threads at once, each
    on its own model and data (started together behind a barrier)."""
    rates: list[float] = []
    barrier = threading.Barrier(n_threads)

    def one() -> None:
        model = build_model(config)
        data = mujoco.MjData(model)
        data.ctrl[SnakeLayout.from_model(model, config).chamber_ctrl[0::2]] = (
            config.max_pressure / 2
        )
        nstep = config.n_substeps
        mujoco.mj_step(model, data, nstep)
        barrier.wait()
        start = time.perf_counter()
        for _ in range(n_steps):
            mujoco.mj_step(model, data, nstep)
        rates.append(n_steps / (time.perf_counter() - start))

    threads = [threading.Thread(target=one) for _ in range(n_threads)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return sum(rates)


def _actions(batch: int, n: int, n_steps: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    rng = np.random.default_rng(0)
    return [
        (
            torch.as_tensor(rng.normal(0.0, 1.0, (batch, n)), dtype=torch.float32),
            torch.as_tensor(rng.uniform(0.45, 1.05, batch), dtype=torch.float32),
        )
        for _ in range(n_steps)
    ]


def batched(config: SnakeConfig, batch: int, n_steps: int, n_threads: int) -> tuple[float, float]:
    """Summed control steps/s of SnakeEnv(batch_size=batch) through ``env.step``, and the same
    count over the wall time spent in its physics call alone (``sim.step_physics``)."""
    env = SnakeEnv(config, batch_size=batch, n_threads=n_threads)
    td = env.reset()
    actions = _actions(batch, config.n_links, n_steps + 1)
    td["action"], td["kf"] = actions[-1]
    env.step(td)
    step_physics, physics_seconds = env.sim.step_physics, [0.0]

    def timed_physics() -> None:
        start = time.perf_counter()
        step_physics()
        physics_seconds[0] += time.perf_counter() - start

    env.sim.step_physics = timed_physics
    start = time.perf_counter()
    for action, kf in actions[:n_steps]:
        td["action"] = action
        td["kf"] = kf
        env.step(td)
    elapsed = time.perf_counter() - start
    return batch * n_steps / elapsed, batch * n_steps / physics_seconds[0]


def dm_control_wrapper(config: SnakeConfig, n_steps: int) -> float:
    """Control steps/s of SerialEnv(1, DMControlWrapper(load(config)))."""
    from torchrl.envs import SerialEnv
    from torchrl.envs.libs.dm_control import DMControlWrapper

    env = SerialEnv(1, lambda: DMControlWrapper(load(config)))
    td = env.reset()
    rng = np.random.default_rng(0)
    n = config.n_links
    actions = [
        torch.as_tensor(
            np.r_[rng.normal(0.0, 1.0, n), rng.uniform(0.45, 1.05)], dtype=torch.float64
        )
        for _ in range(n_steps + 1)
    ]
    key = env.action_key
    td[key] = actions[-1][None].to(env.action_spec.dtype)
    env.step(td)
    start = time.perf_counter()
    for action in actions[:n_steps]:
        td[key] = action[None].to(env.action_spec.dtype)
        env.step(td)
    elapsed = time.perf_counter() - start
    env.close()
    return n_steps / elapsed


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few steps (smoke run)")
    parser.add_argument(
        "--threads", type=int, default=os.cpu_count(), help="threads of the all-cores numbers"
    )
    parser.add_argument("--snake", choices=sorted(PRESETS), default="paper_kf")
    parser.add_argument("--json", action="store_true", help="end with one JSON object")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    config = PRESETS[args.snake]
    budget = 40 if args.quick else 400  # control steps per snake-run, scaled down for big B
    result = {
        "snake": args.snake,
        "raw_bound": raw_bound(config, 5 * budget),
        "raw_bound_all_cores": raw_bound_all_cores(config, 5 * budget, args.threads),
        "batched": {},
        "batched_all_cores": {},
        "physics_bound": {},
        "physics_bound_all_cores": {},
        "threads": args.threads,
        "substeps_per_control_step": config.n_substeps,
        "cpu_count": os.cpu_count(),
        "load_average_1min_at_start": round(os.getloadavg()[0], 2),
    }
    for batch in (1, 4, 16, 64):
        steps = max(5, budget * 4 // max(batch, 4))
        result["batched"][batch], result["physics_bound"][batch] = batched(config, batch, steps, 1)
        result["batched_all_cores"][batch], result["physics_bound_all_cores"][batch] = batched(
            config, batch, steps, args.threads
        )
    result["dm_control_wrapper"] = dm_control_wrapper(config, 2 * budget)
    result["ratios"] = {
        f"{key}_vs_{base}": {
            b: round(v / (result[base][b] if isinstance(result[base], dict) else result[base]), 3)
            for b, v in result[key].items()
        }
        for key, base in (
            ("batched", "raw_bound"),
            ("batched_all_cores", "raw_bound_all_cores"),
            ("batched", "physics_bound"),
            ("batched_all_cores", "physics_bound_all_cores"),
            ("batched", "dm_control_wrapper"),
            ("batched_all_cores", "dm_control_wrapper"),
        )
    }
    for key in ("batched", "batched_all_cores", "physics_bound", "physics_bound_all_cores"):
        result[key] = {b: round(v, 1) for b, v in result[key].items()}
    for key in ("raw_bound", "raw_bound_all_cores", "dm_control_wrapper"):
        result[key] = round(result[key], 1)
    print_table(result)
    if args.json:
        print(json.dumps(result))
    return result


def print_table(result: dict) -> None:
    """The numbers of :func:`main` for a reader."""
    threads = result["threads"]
    print(f"snake {result['snake']}, control steps/s (load {result['load_average_1min_at_start']})")
    print(
        f"  raw mj_step bound (still snake): {result['raw_bound']} (1 core), "
        f"{result['raw_bound_all_cores']} "
        f"({threads} threads)"
    )
    print(f"  DMControlWrapper (1 snake): {result['dm_control_wrapper']}")
    ratios = result["ratios"]
    for b in result["batched"]:
        one = ratios["batched_vs_raw_bound"][b]
        every = ratios["batched_all_cores_vs_raw_bound_all_cores"][b]
        own = ratios["batched_vs_physics_bound"][b]
        own_every = ratios["batched_all_cores_vs_physics_bound_all_cores"][b]
        print(
            f"  B={b:<3} batched {result['batched'][b]:>8} ({one:.0%} of the raw bound, "
            f"{own:.0%} of its physics), {threads} threads {result['batched_all_cores'][b]:>8} "
            f"({every:.0%}, {own_every:.0%})"
        )


if __name__ == "__main__":
    main()
