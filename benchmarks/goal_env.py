"""Benchmark of the snake goal env: control-step throughput and an untrained-policy baseline.

    python -m benchmarks.goal_env                # throughput for B = 1, 4, 8
    python -m benchmarks.goal_env --baseline 24576 --curriculum quick --num-envs 8
    python -m benchmarks.goal_env --loop snake_ppoc --num-envs 8   # training loop vs env
    python -m benchmarks.goal_env --steer 2 --levels 0 3 6 --curriculum paper --steps 600

``--baseline N`` rolls N frames with uniformly random actions and K_f drawn from {0.5, 0.75, 1.0} on
the ``--snake`` preset (default ``paper_kf``, the configs' default snake) and prints the curriculum
level and task counts reached and the return per ``--max-steps`` steps, so a training curve can be
compared against what no learning achieves.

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

``--loop EXPERIMENT --setups`` compares the ways of using the machine's cores side by side: each
of :data:`LOOP_SETUPS` (one core; the batch's physics on 2 threads; 2 collector worker
processes, ``collector.backend=multi``, with the learner on 1 or 2 torch threads, or on 1 with
``collector.overlap=true``, collecting the next batch while learning; one core and ``multi``
with ``compile=true``) for the whole training
loop and each of :data:`ENV_SETUPS` for the env alone (the experiment's env with random actions;
for ``multi``, 2 processes of ``B / 2`` envs each stepping at once), ``--repeats`` times
interleaved (setup order rotated each round, every measurement in a fresh process) so that load
from other jobs hits all setups alike; it prints the median frames/s and peak RSS (the process
and its children) of each, the speedups over one core, loop/env at the same core count and, per
loop setup, how the last batch's time split between waiting for the collector and learning
(``time/collect_s``, ``time/learn_s`` of the trainer's log), and with ``--json`` one JSON object
as the last line (``loop_fps_one_core``, ``loop_fps_all_cores`` (``multi``),
``loop_fps_all_cores_overlap`` (``multi_overlap``), ``env_fps_all_cores``,
``loop_collect_s/<setup>``, ...).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from benchmarks.trainer import frames_per_second, train_briefly
from optionrl.apps.train import compose_config
from optionrl_envs.snake.config import PRESETS, SnakeConfig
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


def baseline(
    frames: int, num_envs: int, curriculum: str, max_steps: int, snake: str = "paper_kf"
) -> dict[str, float]:
    """Task metrics after ``frames`` frames of random actions (DR on, as in the quick run) on
    the snake preset ``snake`` (:data:`~optionrl_envs.snake.config.PRESETS`), and the mean
    reward per step times ``max_steps`` (comparable to the trainer's episode_return)."""
    env = make_snake_goal_env(
        num_envs,
        load_curriculum(curriculum),
        domain_randomization={"enabled": True},
        snake=SnakeConfig.preset(snake),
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
    per_batch = compose_config([f"experiment={experiment}"]).collector.frames_per_batch
    loop = frames_per_second(
        experiment, iterations * int(per_batch), threads=1, overrides=[f"env.num_envs={num_envs}"]
    )
    return {"loop": loop, "env": throughput(num_envs, steps, curriculum)}


MULTI = ["collector.backend=multi", "collector.workers=2"]
#: Training-loop setups of ``--loop --setups``: name -> (overrides, torch threads of the learner,
#: the :data:`ENV_SETUPS` entry using the same cores).
LOOP_SETUPS = {
    "one_core": ([], 1, "one_core"),
    "physics_threads": (["env.factory.physics_threads=2"], 1, "physics_threads"),
    "multi": (MULTI, 1, "multi"),
    "multi_torch2": (MULTI, 2, "multi"),  # the learner on 2 threads while the workers wait
    # the workers collect the next batch while the learner learns (optionrl/train/overlap.py)
    "multi_overlap": ([*MULTI, "collector.overlap=true"], 1, "multi"),
    # compile=true: the learner's minibatch step under torch.compile, and with one process the
    # acting policy too (multi's workers act eagerly; docs/training.md, "Compiling")
    "one_core_compiled": (["compile=true"], 1, "one_core"),
    "multi_compiled": ([*MULTI, "compile=true"], 1, "multi"),
}
#: Env-alone setups: name -> (processes stepping ``B / processes`` envs each, physics threads).
ENV_SETUPS = {"one_core": (1, 1), "physics_threads": (1, 2), "multi": (2, 1)}


def tree_rss_mb(pid: int) -> float:
    """Resident memory of process ``pid`` and all its descendants, in MiB (Linux /proc)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        todo += children.get(p, [])
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            continue
    return total / 1024


class PeakRSS:
    """Samples :func:`tree_rss_mb` of this process every ``interval`` s; ``peak`` is the max."""

    def __init__(self, interval: float = 0.25) -> None:
        self.peak, self._stop = 0.0, threading.Event()
        self._thread = threading.Thread(target=self._run, args=(interval,), daemon=True)

    def _run(self, interval: float) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, tree_rss_mb(os.getpid()))
            self._stop.wait(interval)

    def __enter__(self) -> PeakRSS:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, tree_rss_mb(os.getpid()))


def busy_cpu_seconds() -> float:
    """CPU seconds the whole machine spent busy (not idle or waiting), from /proc/stat."""
    fields = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


def own_cpu_seconds() -> float:
    """CPU seconds of this process and its reaped children."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _experiment_env(experiment: str, num_envs: int, physics_threads: int):
    """The experiment's env with ``num_envs`` envs as the trainer builds it (batching, env
    transforms, normalisation), without the option transforms and the trainer."""
    from optionrl.apps.builders import build_env
    from optionrl.apps.train import compose_config

    overrides = [f"experiment={experiment}", f"env.num_envs={num_envs}"]
    cfg = compose_config(overrides)
    if "physics_threads" in cfg.env.factory:
        cfg = compose_config([*overrides, f"env.factory.physics_threads={physics_threads}"])
    return build_env(cfg.env, n_options=None, seed=0)


def _env_steps(experiment, num_envs, physics_threads, steps, seed, barrier=None, out=None):
    """Frames/s of the experiment's env stepping ``steps`` random actions (after one warm-up
    step); waits at ``barrier`` (if any) before the clock starts, puts the rate on ``out``."""
    torch.set_num_threads(1)
    env = _experiment_env(experiment, num_envs, physics_threads)
    env.set_seed(seed)
    td = env.reset()
    td.update(env.full_action_spec.rand())
    _, td = env.step_and_maybe_reset(td)
    if barrier is not None:
        barrier.wait()
    start = time.perf_counter()
    for _ in range(steps):
        td.update(env.full_action_spec.rand())
        _, td = env.step_and_maybe_reset(td)
    rate = env.batch_size.numel() * steps / (time.perf_counter() - start)
    if out is not None:
        out.put(rate)
    return rate


def env_fps(experiment: str, num_envs: int, steps: int, processes: int, threads: int) -> float:
    """Frames/s of the experiment's env alone: ``processes`` processes of ``num_envs /
    processes`` envs each, stepping at once (their summed rate), ``threads`` physics threads."""
    if processes == 1:
        return _env_steps(experiment, num_envs, threads, steps, seed=0)
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    barrier, out = ctx.Barrier(processes), ctx.Queue()
    args = (experiment, num_envs // processes, threads, steps)
    procs = [
        ctx.Process(target=_env_steps, args=(*args, i, barrier, out)) for i in range(processes)
    ]
    for p in procs:
        p.start()
    rates = [out.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def measure_setup(kind: str, setup: str, experiment: str, num_envs: int, amount: int) -> dict:
    """One measurement of ``--loop --setups`` in this process: frames/s and peak RSS (MiB) of
    the training loop (``kind="loop"``, ``amount`` iterations) or of the env alone
    (``"env"``, ``amount`` steps) under ``setup``."""
    start = time.monotonic(), busy_cpu_seconds(), own_cpu_seconds()
    split = {}
    with PeakRSS() as rss:
        if kind == "loop":
            overrides, torch_threads, _ = LOOP_SETUPS[setup]
            per_batch = int(compose_config([f"experiment={experiment}"]).collector.frames_per_batch)
            metrics = train_briefly(
                experiment,
                amount * per_batch,
                threads=torch_threads,
                overrides=[f"env.num_envs={num_envs}", *overrides],
            )
            fps = amount * per_batch / (60 * metrics["wall_time_min"])
            # the last batch's: steady state, past the collector's start-up; and the batches'
            # median rate from the second on (the first fills an overlapped pipeline)
            split = {
                "collect_s": metrics["time/collect_s"],
                "learn_s": metrics["time/learn_s"],
                "steady_fps": statistics.median(metrics["batch_frames_per_s"][1:]),
            }
        else:
            fps = env_fps(experiment, num_envs, amount, *ENV_SETUPS[setup])
    end = time.monotonic(), busy_cpu_seconds(), own_cpu_seconds()
    wall, busy, own = (b - a for a, b in zip(start, end, strict=True))
    # cores kept busy by other jobs meanwhile: the share of the machine this setup did not get
    other = max(busy - own, 0.0) / wall
    return {"fps": fps, "peak_rss_mb": rss.peak, "other_cores": other} | split


def _measure_in_subprocess(*args) -> dict:
    code = (
        "import json, sys; from benchmarks.goal_env import measure_setup; "
        "print(json.dumps(measure_setup(*json.loads(sys.argv[1]))))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, json.dumps(args)],
        capture_output=True,
        text=True,
        check=False,
        cwd=Path(__file__).resolve().parents[1],  # the repository root: ``benchmarks`` importable
    )
    if done.returncode != 0:
        raise RuntimeError(f"measurement {args} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def compare_setups(
    experiment: str,
    num_envs: int,
    iterations: int,
    steps: int,
    repeats: int,
    max_other_cores: float | None = None,
    retries: int = 5,
    only: Sequence[str] | None = None,
) -> dict[str, float]:
    """Median frames/s and peak RSS of every setup of :data:`LOOP_SETUPS` (or of ``only`` and
    ``one_core``), loop and env alone, measured ``repeats`` times interleaved (the order rotates
    each round); ``physics_threads`` only for an env factory that takes them. A sample during
    which other jobs kept more than ``max_other_cores`` cores busy is taken again (at most
    ``retries`` times, 30 s apart)."""
    from optionrl.apps.train import compose_config

    factory = compose_config([f"experiment={experiment}"]).env.factory
    threads = "physics_threads" in factory
    chosen = LOOP_SETUPS if only is None else ["one_core", *(n for n in only if n != "one_core")]
    names = [n for n in chosen if n != "physics_threads" or threads]
    runs = [("loop", n) for n in names]
    runs += [("env", e) for e in dict.fromkeys(LOOP_SETUPS[n][2] for n in names)]
    samples: dict[tuple[str, str], list[dict]] = {run: [] for run in runs}
    for r in range(repeats):
        for kind, name in runs[r % len(runs) :] + runs[: r % len(runs)]:
            amount = iterations if kind == "loop" else steps
            for attempt in range(retries + 1):
                sample = _measure_in_subprocess(kind, name, experiment, num_envs, amount)
                busy = max_other_cores is not None and sample["other_cores"] > max_other_cores
                print(
                    f"  round {r + 1}: {kind} {name}: {sample['fps']:.0f} frames/s (other jobs "
                    f"kept {sample['other_cores']:.2f} cores busy)"
                    + (", taken again" if busy and attempt < retries else ""),
                    flush=True,
                )
                if not busy or attempt == retries:
                    break
                time.sleep(30)
            samples[kind, name].append(sample)
    out: dict[str, float] = {}
    for (kind, name), values in samples.items():
        out[f"{kind}_fps/{name}"] = statistics.median(v["fps"] for v in values)
        out[f"{kind}_peak_rss_mb/{name}"] = max(v["peak_rss_mb"] for v in values)
        out[f"{kind}_fps_samples/{name}"] = [round(v["fps"], 1) for v in values]
        out[f"{kind}_other_cores/{name}"] = [round(v["other_cores"], 2) for v in values]
        if kind == "loop":
            for part in ("collect_s", "learn_s", "steady_fps"):
                out[f"loop_{part}/{name}"] = statistics.median(v[part] for v in values)
    for name in names:
        out[f"loop_speedup/{name}"] = out[f"loop_fps/{name}"] / out["loop_fps/one_core"]
        env_name = LOOP_SETUPS[name][2]
        out[f"loop_over_env/{name}"] = out[f"loop_fps/{name}"] / out[f"env_fps/{env_name}"]
    summary = {
        "loop_fps_one_core": "loop_fps/one_core",
        "loop_fps_all_cores": "loop_fps/multi",
        "loop_fps_all_cores_overlap": "loop_fps/multi_overlap",
        "env_fps_one_core": "env_fps/one_core",
        "env_fps_all_cores": "env_fps/multi",
    }
    return out | {name: out[key] for name, key in summary.items() if key in out}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100, help="control steps per batch size")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--curriculum", default="quick")
    parser.add_argument("--baseline", type=int, default=0, help="frames of the random baseline")
    parser.add_argument("--max-steps", type=int, default=500)
    parser.add_argument(
        "--snake", default="paper_kf", choices=sorted(PRESETS), help="snake preset (--baseline)"
    )
    parser.add_argument("--loop", metavar="EXPERIMENT", help="time this training experiment")
    parser.add_argument("--iterations", type=int, default=5, help="training iterations (--loop)")
    parser.add_argument("--setups", action="store_true", help="compare LOOP_SETUPS (--loop)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds (--setups)")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=sorted(LOOP_SETUPS),
        help="these loop setups and one_core, with the env setups they use (--setups)",
    )
    parser.add_argument("--json", action="store_true", help="end with a JSON line (--setups)")
    parser.add_argument(
        "--max-other-cores",
        type=float,
        help="retake a sample during which other jobs kept more cores busy (--setups)",
    )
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
    if args.loop and args.setups:
        b = args.num_envs[0]
        result = compare_setups(
            args.loop,
            b,
            args.iterations,
            args.steps,
            args.repeats,
            args.max_other_cores,
            only=args.only,
        )
        print(
            f"B={b}, {args.iterations} iterations / {args.steps} env steps, median of "
            f"{args.repeats} interleaved rounds:"
        )
        for name in [n for n in LOOP_SETUPS if f"loop_fps/{n}" in result]:
            print(
                f"  {name:16s} loop {result[f'loop_fps/{name}']:6.0f} frames/s "
                f"(x{result[f'loop_speedup/{name}']:.2f}, peak RSS "
                f"{result[f'loop_peak_rss_mb/{name}']:.0f} MiB)   env alone "
                f"{result[f'env_fps/{LOOP_SETUPS[name][2]}']:6.0f} frames/s (peak RSS "
                f"{result[f'env_peak_rss_mb/{LOOP_SETUPS[name][2]}']:.0f} MiB)   loop/env "
                f"{result[f'loop_over_env/{name}']:.2f}   from batch 2 on "
                f"{result[f'loop_steady_fps/{name}']:6.0f} frames/s   last batch: collect "
                f"{result[f'loop_collect_s/{name}']:.2f} s, learn "
                f"{result[f'loop_learn_s/{name}']:.2f} s"
            )
        if args.json:
            print(json.dumps(result))
        return
    if args.loop:
        b = args.num_envs[0]
        rates = loop_and_env(args.loop, b, args.iterations, args.steps, args.curriculum)
        print(f"B={b}: training loop {rates['loop']:.0f} frames/s, env alone ", end="")
        print(f"{rates['env']:.0f} frames/s, loop/env {rates['loop'] / rates['env']:.2f}")
        return
    if args.baseline:
        metrics = baseline(
            args.baseline, args.num_envs[0], args.curriculum, args.max_steps, args.snake
        )
        keys = ("task_level", "task_count", "task_reached", "task_starved", "task_missed")
        print(" ".join(f"{k}={metrics[k]:.0f}" for k in keys), end=" ")
        print(f"episode_return={metrics['episode_return']:.1f}")
        return
    for b in args.num_envs:
        rate = throughput(b, args.steps, args.curriculum)
        print(f"B={b}: {rate:.0f} snake control steps/s ({1e3 / rate:.2f} ms per snake step)")


if __name__ == "__main__":
    main()
