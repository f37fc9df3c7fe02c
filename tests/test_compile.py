"""``compile=true``: the option paths trace into whole graphs, and a compiled run is the eager
run up to floating-point rounding (the same random numbers: ``enable_compile``)."""

import pytest
import torch
from torch._dynamo.utils import counters
from torchrl.envs.utils import ExplorationType, set_exploration_type

from optionrl.apps.experiment import build_experiment
from optionrl.apps.train import compose_config, run
from optionrl.modules.networks import OptionEncoding
from optionrl.train.checkpoint import load_checkpoint
from optionrl.train.learner import loss_total

OPTION_ALGOS = ("ppoc", "dac", "moc", "ioc")


@pytest.mark.slow
@pytest.mark.parametrize("algo", OPTION_ALGOS)
def test_the_option_paths_trace_without_graph_breaks(algo):
    """A break (a tensor read into Python, e.g. a bounds check) splits a compiled call into
    small graphs and loses most of the gain (docs/training.md, "Compiling")."""
    experiment = build_experiment(compose_config(["experiment=tiny", f"algo={algo}"]))
    try:
        algorithm = experiment.algorithm
        with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
            batch = experiment.env.rollout(8, algorithm.policy, break_when_any_done=False)
            algorithm.advantage(batch)
            acting = torch._dynamo.explain(algorithm.policy)(batch[:, 0].exclude("next"))
        assert acting.graph_break_count == 0, acting.break_reasons

        def loss_and_backward(minibatch):
            loss_total(algorithm.loss(minibatch)).backward()

        learning = torch._dynamo.explain(loss_and_backward)(batch.reshape(-1))
        # the one break is the backward call itself: the loss is one graph
        assert learning.graph_count == 1, learning.break_reasons
    finally:
        experiment.close()
        torch._dynamo.reset()


#: Short runs: every option algorithm on Four Rooms (discrete actions), flat PPO on Pendulum
#: (a tanh-Gaussian policy); each 2 iterations with 2 epochs of minibatches.
SHORT_RUNS = {
    **{f"{algo}_four_rooms": ["experiment=tiny", f"algo={algo}"] for algo in OPTION_ALGOS},
    "ppo_pendulum": [
        "experiment=pendulum_ppo",
        "total_frames=512",
        "collector.frames_per_batch=256",
        "env.num_envs=2",
        "algo.hidden=[16,16]",
        "algo.epochs=2",
        "algo.minibatch_size=64",
    ],
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SHORT_RUNS))
def test_a_compiled_run_is_the_eager_run_up_to_rounding(tmp_path, name):
    """Eager and compiled (collection, advantages, minibatch updates): the same losses and,
    after the updates, the same weights to 1e-6. A miswired compiled step (another loss, no
    backward, other random draws) is off by far more: one other action draw changes the
    batch."""
    base = [*SHORT_RUNS[name], "eval.every=0"]
    eager = run(compose_config([*base, f"run_dir={tmp_path / 'eager'}"]))
    torch._dynamo.reset()
    counters.clear()
    compiled = run(compose_config([*base, "compile=true", f"run_dir={tmp_path / 'compiled'}"]))
    # compiled indeed: the acting policy's graph and the loss's (once per stage's frozen parts)
    assert counters["stats"]["unique_graphs"] >= 2
    torch._dynamo.reset()
    for key, value in eager.items():
        if key.startswith("train/") or key.startswith("episode"):
            assert compiled[key] == pytest.approx(value, rel=1e-4, abs=1e-6), key
    saved = [
        load_checkpoint(tmp_path / run_name / "checkpoints" / "last.pt")
        for run_name in ("eager", "compiled")
    ]
    assert saved[0]["model"].keys() == saved[1]["model"].keys()
    for key, value in saved[0]["model"].items():
        if value.is_floating_point():
            torch.testing.assert_close(saved[1]["model"][key], value, rtol=1e-5, atol=1e-6)
    counted = [{k: v for k, v in s["counters"].items() if k != "wall_time"} for s in saved]
    assert counted[0] == counted[1] and counted[0]["frames"] > 0


@pytest.mark.slow
def test_a_bad_option_index_still_fails_when_compiled():
    """The bounds check is skipped while compiling; the compiled lookup checks bounds itself."""
    encoding = OptionEncoding(3)
    compiled = torch.compile(lambda option: encoding(option) * 2.0)
    assert compiled(torch.tensor([0, 2])).tolist() == [[2.0, 0.0, 0.0], [0.0, 0.0, 2.0]]
    with pytest.raises(RuntimeError, match="out of bounds"):
        compiled(torch.tensor([0, 5]))
    torch._dynamo.reset()
