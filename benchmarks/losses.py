"""Timing of the option machinery against the flat TorchRL equivalents.

Run: ``python -m benchmarks.losses [--obs-dim 20 --act-dim 4 --options 4] [--json] [--quick]``.
Measures, with the paper's 2x128 MLPs: one executor step (B = 1 and 64) vs the intra-option
actor alone (the same-size TorchRL ``ProbabilisticTensorDictSequential``); OptionGAE vs TorchRL
``GAE`` on a [8, 512] rollout; PPOCLoss forward + backward vs ``ClipPPOLoss`` on a minibatch
of 256.

An executor step runs three networks (termination, policy over options, intra-option actor)
where the flat actor runs one, and PPOCLoss trains four where ``ClipPPOLoss`` trains two. Two
more pairs separate that cost from the option machinery's own: ``executor_vs_networks_b64``
times the executor against the actor plus one forward pass of the termination and option-policy
networks on the same batch, ``ppoc_loss_vs_networks`` PPOCLoss against ``ClipPPOLoss`` plus a
forward and backward pass of those two networks (their outputs summed) on the same minibatch.
A ratio near 1 there means the rest of the gap is the networks themselves. Two floors bound
what any implementation that keeps those networks can reach: ``executor_floor_b64`` times the
actor plus the bare MLPs of the termination and option-policy networks (their ``torchrl`` MLP
bodies on inputs built beforehand: no option code, sigmoid, distribution or sampling) against
the actor alone, ``ppoc_loss_floor`` ``ClipPPOLoss`` plus a forward and backward pass of those
bare MLPs against ``ClipPPOLoss`` alone.

Each pair is timed side by side: the two calls alternate (in alternating order) for
``--repeats`` rounds (``--repeats // 5 + 1`` for the advantage), after warm-up calls, and each
time is the median over the rounds. Every call is timed on two clocks: wall time and the
calling thread's CPU time (``time.thread_time``; with one torch thread, CPU autograd runs on
that thread too), which leaves out the time other processes hold the core, so on a shared
machine ``ratio_cpu`` is the steadier number. ``--json`` prints one JSON object:

- ``ratios`` / ``ratios_cpu``: ours / theirs per benchmark (``executor_b1``,
  ``executor_b64``, ``option_gae``, ``ppoc_loss``), wall and CPU time;
- ``timings_us``: per benchmark ``ours`` / ``theirs`` (wall) and ``ours_cpu`` /
  ``theirs_cpu`` medians in microseconds;
- ``repeats`` (rounds per benchmark), ``threads``, ``options``, ``torch``,
  ``load_average_1min_at_start``;
- ``ppoc_loss_ratio``, ``option_gae_ratio``, ``executor_ratio_b64``: the CPU-time ratios of
  ``ppoc_loss``, ``option_gae`` and ``executor_b64`` under the names of the targets.

``--quick`` (smoke run) times one round after one warm-up call: its numbers are not timings.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from optionrl.modules import build_option_agent
from optionrl.objectives.ppoc import PPOCLoss
from optionrl.objectives.value import OptionGAE

BENCHMARKS: tuple[str, ...] = (
    "executor_b1",
    "executor_b64",
    "option_gae",
    "ppoc_loss",
    "executor_vs_networks_b64",
    "ppoc_loss_vs_networks",
    "executor_floor_b64",
    "ppoc_loss_floor",
)


def time_pair(
    ours: Callable[[], object], theirs: Callable[[], object], repeats: int, warmup: int = 3
) -> dict[str, float]:
    """Median wall / thread-CPU times (us) of two callables timed alternately, their ratios."""
    for _ in range(warmup):
        ours()
        theirs()
    wall: dict[str, list[float]] = {"ours": [], "theirs": []}
    cpu: dict[str, list[float]] = {"ours": [], "theirs": []}
    pair = [("ours", ours), ("theirs", theirs)]
    for i in range(repeats):
        for name, fn in pair if i % 2 == 0 else pair[::-1]:
            wall_start, cpu_start = time.perf_counter(), time.thread_time()
            fn()
            cpu[name].append(time.thread_time() - cpu_start)
            wall[name].append(time.perf_counter() - wall_start)
    out = {"repeats": repeats}
    for suffix, samples in (("", wall), ("_cpu", cpu)):
        for name, values in samples.items():
            out[name + suffix] = 1e6 * statistics.median(values)
        out["ratio" + suffix] = out["ours" + suffix] / out["theirs" + suffix]
    return out


def _rollout(agent, obs_dim: int, batch: int, steps: int) -> TensorDict:
    """A [batch, steps] rollout in a collector's layout: the state of step t is the next state
    of step t - 1 except after an episode's end (1% of the steps), where it is a reset state."""
    next_obs = torch.randn(batch, steps, obs_dim)
    done = torch.rand(batch, steps, 1) < 0.01
    is_init = torch.cat([torch.rand(batch, 1, 1) < 0.01, done[:, :-1]], 1)
    obs = torch.cat([torch.randn(batch, 1, obs_dim), next_obs[:, :-1]], 1)
    obs = torch.where(is_init, torch.randn(batch, steps, obs_dim), obs)
    td = TensorDict(
        {
            "observation": obs,
            "prev_option": torch.randint(0, agent.n_options, (batch, steps)),
            "is_init": is_init,
        },
        batch_size=[batch, steps],
    )
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        agent.executor(td)
    td["next"] = TensorDict(
        {
            "observation": next_obs,
            "reward": torch.randn(batch, steps, 1),
            "done": done,
            "terminated": done.clone(),
        },
        batch_size=[batch, steps],
    )
    return td


def bare_networks(
    agent, obs: torch.Tensor, prev_option: torch.Tensor
) -> Callable[[], torch.Tensor]:
    """The termination and option-policy MLP bodies on ``obs`` (and w_{t-1}'s one-hot code),
    their inputs built here, once: the arithmetic of the two networks and nothing else. The sum
    of their outputs is returned (a scalar to backpropagate from)."""
    termination = agent.termination.module.net  # an OptionConditionedMLP, shared layout
    termination_input = torch.cat([obs, termination.encoding(prev_option).to(obs.dtype)], -1)
    option_body = agent.option_policy.module.body

    def forward() -> torch.Tensor:
        return termination.body(termination_input).sum() + option_body(obs).sum()

    return forward


def run(
    obs_dim: int, act_dim: int, n_options: int, repeats: int, warmup: int
) -> dict[str, dict[str, float]]:
    """{benchmark: time_pair(...)} for every one of ``BENCHMARKS``."""
    torch.manual_seed(0)
    agent = build_option_agent(obs_dim, Bounded(-1.0, 1.0, shape=(act_dim,)), n_options)
    value_net = TensorDictModule(
        lambda obs: agent.critic.module(obs)[..., :1],
        in_keys=["observation"],
        out_keys=["state_value"],
    )
    results = {}

    for batch in (1, 64):
        td = _rollout(agent, obs_dim, batch, 1)[:, 0].exclude("next")

        def executor_step(td=td):
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                agent.executor(td.clone())

        def actor_step(td=td):
            with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
                agent.policy(td.clone())

        results[f"executor_b{batch}"] = time_pair(executor_step, actor_step, repeats, warmup)

    obs, prev = [td["observation"]], td["prev_option"]  # the B = 64 step

    def three_networks():
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            agent.termination.prob(obs, prev)
            agent.option_policy.dist(obs)
            agent.policy(td.clone())

    results["executor_vs_networks_b64"] = time_pair(executor_step, three_networks, repeats, warmup)
    bare_step = bare_networks(agent, obs[0], prev)

    def actor_and_bare_networks(td=td):
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            bare_step()
            agent.policy(td.clone())

    results["executor_floor_b64"] = time_pair(actor_and_bare_networks, actor_step, repeats, warmup)

    rollout = _rollout(agent, obs_dim, 8, 512)
    ours = OptionGAE.from_agent(agent, gamma=0.99, lmbda=0.95)
    theirs = GAE(gamma=0.99, lmbda=0.95, value_network=value_net)

    def torchrl_gae():
        with torch.no_grad():
            theirs(rollout.clone())

    results["option_gae"] = time_pair(
        lambda: ours(rollout.clone()), torchrl_gae, repeats // 5 + 1, warmup
    )

    ours(rollout)
    minibatch = rollout.reshape(-1)[:256]
    ppoc = PPOCLoss(agent)  # the CLI's settings: no entropy bonus, normalised advantage
    clip = ClipPPOLoss(
        agent.policy,
        value_net,
        functional=False,
        entropy_coeff=ppoc.entropy_coeff,
        normalize_advantage=ppoc.normalize_advantage,
    )
    clip_batch = minibatch.clone()

    def step(loss_module, data):
        out = loss_module(data)
        agent.zero_grad()
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()

    results["ppoc_loss"] = time_pair(
        lambda: step(ppoc, minibatch), lambda: step(clip, clip_batch), repeats, warmup
    )
    batch_obs = [minibatch["observation"]]
    batch_prev = minibatch["prev_option"]

    def clip_and_two_networks():
        out = clip(clip_batch)
        agent.zero_grad()
        extra = agent.termination.prob(batch_obs, batch_prev).sum()
        extra = extra + agent.option_policy.dist(batch_obs).logits.sum()
        (sum(v for k, v in out.items() if k.startswith("loss_")) + extra).backward()

    results["ppoc_loss_vs_networks"] = time_pair(
        lambda: step(ppoc, minibatch), clip_and_two_networks, repeats, warmup
    )
    bare_batch = bare_networks(agent, minibatch["observation"], batch_prev)

    def clip_and_bare_networks():
        out = clip(clip_batch)
        agent.zero_grad()
        (sum(v for k, v in out.items() if k.startswith("loss_")) + bare_batch()).backward()

    results["ppoc_loss_floor"] = time_pair(
        clip_and_bare_networks, lambda: step(clip, clip_batch), repeats, warmup
    )
    return results


def _print_text(results: dict[str, dict[str, float]]) -> None:
    labels = {
        "executor_b1": ("executor step  B=  1", "intra-option actor alone", "us", 1.0),
        "executor_b64": ("executor step  B= 64", "intra-option actor alone", "us", 1.0),
        "option_gae": ("advantage [8, 512]: OptionGAE", "TorchRL GAE", "ms", 1e3),
        "ppoc_loss": ("loss fwd+bwd [256]: PPOCLoss", "ClipPPOLoss", "ms", 1e3),
        "executor_vs_networks_b64": (
            "executor step  B= 64",
            "actor + termination + option-policy nets",
            "us",
            1.0,
        ),
        "ppoc_loss_vs_networks": (
            "loss fwd+bwd [256]: PPOCLoss",
            "ClipPPOLoss + termination + option-policy nets",
            "ms",
            1e3,
        ),
        "executor_floor_b64": ("actor + bare MLPs of the two nets B=64", "actor alone", "us", 1.0),
        "ppoc_loss_floor": ("ClipPPOLoss + bare MLPs fwd+bwd [256]", "ClipPPOLoss", "ms", 1e3),
    }
    for name, (ours, theirs, unit, scale) in labels.items():
        r = results[name]
        print(
            f"{ours}: {r['ours'] / scale:8.2f} {unit}   {theirs}: {r['theirs'] / scale:8.2f} "
            f"{unit}   ratio {r['ratio']:4.2f}   (CPU time: {r['ours_cpu'] / scale:8.2f} / "
            f"{r['theirs_cpu'] / scale:8.2f} {unit}, ratio {r['ratio_cpu']:4.2f})"
        )


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--obs-dim", type=int, default=20)
    parser.add_argument("--act-dim", type=int, default=4)
    parser.add_argument("--options", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=100, help="timed rounds (>= 5 for medians)")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quick", action="store_true", help="one round, one warm-up (smoke run)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    repeats, warmup = (1, 1) if args.quick else (args.repeats, 3)
    load = round(os.getloadavg()[0], 2)
    results = run(args.obs_dim, args.act_dim, args.options, repeats, warmup)
    times = ("ours", "theirs", "ours_cpu", "theirs_cpu")
    summary = {
        "ratios": {name: round(r["ratio"], 3) for name, r in results.items()},
        "ratios_cpu": {name: round(r["ratio_cpu"], 3) for name, r in results.items()},
        "timings_us": {name: {k: round(r[k], 1) for k in times} for name, r in results.items()},
        "repeats": {name: r["repeats"] for name, r in results.items()},
        "threads": torch.get_num_threads(),
        "options": args.options,
        "torch": torch.__version__,
        "load_average_1min_at_start": load,
    }
    # the names the scale issue's targets use (thread-CPU ratios, the steadier on a shared
    # machine): PPOCLoss <= 1.3x ClipPPOLoss, OptionGAE <= 1.2x GAE, executor <= 1.5x at B = 64
    summary |= {
        "ppoc_loss_ratio": summary["ratios_cpu"]["ppoc_loss"],
        "option_gae_ratio": summary["ratios_cpu"]["option_gae"],
        "executor_ratio_b64": summary["ratios_cpu"]["executor_b64"],
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"torch {torch.__version__}, threads {torch.get_num_threads()}, K={args.options}, "
            f"load average {load}"
        )
        _print_text(results)
    return summary


if __name__ == "__main__":
    main()
