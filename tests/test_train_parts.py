"""Trainer building blocks: checkpoints, diagnostics, task hooks."""

import logging
import math
import random

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import (
    Compose,
    ExplorationType,
    RewardSum,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import exploration_type

from optionrl.train.checkpoint import (
    CheckpointError,
    load_checkpoint,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from optionrl.train.diagnostics import (
    COLLAPSED_SHARE,
    DITHERING_DURATION,
    OptionHealth,
    episode_stats,
    option_stats,
)
from optionrl.train.evaluation import evaluate
from optionrl.train.task_hooks import collect_task_state, restore_task_state, task_metrics
from optionrl_envs.four_rooms import FourRoomsEnv


# ---------------------------------------------------------------- checkpoints
def test_checkpoint_round_trip_is_atomic(tmp_path):
    path = save_checkpoint(tmp_path / "ck" / "last.pt", {"model": {"w": torch.arange(3)}})
    assert path.is_file() and not list(path.parent.glob("*.tmp"))
    state = load_checkpoint(path, required=("model",))
    assert torch.equal(state["model"]["w"], torch.arange(3))


def test_corrupt_checkpoint_names_the_file(tmp_path):
    path = save_checkpoint(tmp_path / "last.pt", {"model": {"w": torch.randn(100)}})
    path.write_bytes(path.read_bytes()[:50])  # truncated, like a killed copy
    with pytest.raises(CheckpointError, match=r"last\.pt is corrupt"):
        load_checkpoint(path)


def test_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        load_checkpoint(tmp_path / "nope.pt")
    torch.save({"weights": 1}, tmp_path / "foreign.pt")
    with pytest.raises(CheckpointError, match="not an optionrl checkpoint"):
        load_checkpoint(tmp_path / "foreign.pt")
    torch.save({"format_version": 99}, tmp_path / "future.pt")
    with pytest.raises(CheckpointError, match="format version 99"):
        load_checkpoint(tmp_path / "future.pt")
    save_checkpoint(tmp_path / "partial.pt", {"model": {}})
    with pytest.raises(CheckpointError, match=r"lacks sections \['optimizer'\]"):
        load_checkpoint(tmp_path / "partial.pt", required=("model", "optimizer"))


def test_rng_state_round_trip():
    state = rng_state()
    a = (random.random(), np.random.rand(), torch.rand(1).item())  # noqa: NPY002
    set_rng_state(state)
    b = (random.random(), np.random.rand(), torch.rand(1).item())  # noqa: NPY002
    assert a == b


# ---------------------------------------------------------------- diagnostics
def make_option_batch() -> TensorDict:
    # env 0: starts at t=0 (is_init), t=2 (termination), t=4 (is_init) -> 3 segments
    # env 1: no start inside the batch except a termination at t=3 -> 2 segments (one cut)
    is_init = torch.tensor([[1, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 0]], dtype=torch.bool)
    termination = torch.tensor([[0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0]], dtype=torch.bool)
    option = torch.tensor([[0, 0, 1, 1, 1, 1], [2, 2, 2, 0, 0, 0]])
    return TensorDict(
        {"is_init": is_init.unsqueeze(-1), "termination": termination, "option": option},
        batch_size=[2, 6],
    )


def test_option_stats_hand_computed():
    stats = option_stats(make_option_batch(), n_options=3)
    assert stats["option_usage/0"] == pytest.approx(5 / 12)
    assert stats["option_usage/1"] == pytest.approx(4 / 12)
    assert stats["option_usage/2"] == pytest.approx(3 / 12)
    assert stats["termination_rate"] == pytest.approx(2 / 10)  # 10 non-init steps
    assert stats["option_duration"] == pytest.approx(12 / 5)
    # every termination changed the option here, so runs = segments; switches at env 0 t=2 and
    # env 1 t=3, over the 9 steps that follow a step of their episode (env 0: t=1,2,3,5)
    assert stats["option_run_length"] == pytest.approx(12 / 5)
    assert stats["option_switch_rate"] == pytest.approx(2 / 9)
    # 5/12 ln(12/5) + 4/12 ln 3 + 3/12 ln 4, by hand: 0.3648 + 0.3662 + 0.3466
    assert stats["option_usage_entropy"] == pytest.approx(1.0776, abs=1e-4)


def test_option_run_length_ends_at_switches_and_at_episode_starts():
    # one trajectory of two episodes; the second starts under the option the first ended with
    option = torch.tensor([0, 0, 1, 1, 1, 1, 0])
    is_init = torch.tensor([1, 0, 0, 0, 1, 0, 0], dtype=torch.bool)
    termination = torch.tensor([0, 0, 1, 0, 0, 0, 1], dtype=torch.bool)
    batch = TensorDict(
        {"is_init": is_init.unsqueeze(-1), "termination": termination, "option": option},
        batch_size=[7],
    )
    # runs: [0 0] [1 1] | [1 1] [0]: 7 steps / 4 runs
    assert option_stats(batch, n_options=2)["option_run_length"] == pytest.approx(7 / 4)


def test_option_run_length_ignores_terminations_that_keep_the_option():
    batch = make_option_batch()
    # env 0's termination at t=2 picks option 0 again; its new episode at t=4 takes option 1
    batch.set("option", torch.tensor([[0, 0, 0, 0, 1, 1], [2, 2, 2, 0, 0, 0]]))
    stats = option_stats(batch, n_options=3)
    assert stats["option_duration"] == pytest.approx(12 / 5)  # still 5 segments
    # runs: env 0 t=0 and t=4 (episode starts; t=4 is no switch), env 1 t=0 (cut) and t=3
    assert stats["option_run_length"] == pytest.approx(12 / 4)
    assert stats["option_switch_rate"] == pytest.approx(1 / 9)


def test_option_usage_entropy_is_zero_for_one_option_and_log_k_for_even_use():
    batch = make_option_batch()
    batch.set("option", torch.zeros(2, 6, dtype=torch.long))
    assert option_stats(batch, n_options=3)["option_usage_entropy"] == 0.0
    batch.set("option", torch.arange(12).reshape(2, 6) % 4)
    assert option_stats(batch, n_options=4)["option_usage_entropy"] == pytest.approx(math.log(4))


@pytest.mark.parametrize("exploration", [ExplorationType.DETERMINISTIC, ExplorationType.RANDOM])
def test_evaluate_rolls_out_under_the_exploration_type_it_is_given(exploration):
    env = TransformedEnv(FourRoomsEnv(max_steps=4), Compose(StepCounter(), RewardSum()))
    seen = set()

    def policy(td):
        seen.add(exploration_type())
        return td.set("action", env.action_spec.rand())

    metrics = evaluate(env, policy, max_steps=6, exploration=exploration)
    assert seen == {exploration}
    assert metrics["eval/episodes"] == 1.0 and metrics["eval/episode_length"] == 4.0
    assert not any(k.startswith("eval/option") for k in metrics)  # no n_options: a flat policy


def _health(top: float, duration: float) -> dict[str, float]:
    return {
        "option_top_share": top,
        "option_duration": duration,
        "option_collapsed": float(top > COLLAPSED_SHARE),
        "option_dithering": float(duration < DITHERING_DURATION),
    }


def test_option_health_warns_after_patience_unhealthy_batches_naming_the_state(caplog):
    health = OptionHealth(patience=3)
    collapsed, dithering, healthy = _health(0.97, 40.0), _health(0.5, 1.5), _health(0.6, 8.0)
    with caplog.at_level(logging.WARNING, logger="optionrl.train.diagnostics"):
        for _ in range(2):
            health.update(collapsed)
        assert not caplog.records  # not yet: 2 < patience
        health.update(dithering)  # a third unhealthy batch (the other state)
        assert len(caplog.records) == 1
        assert "dithering: option executions last 1.50 steps" in caplog.records[0].getMessage()
        health.update(collapsed)
        assert len(caplog.records) == 1  # warned once per streak
        health.update(healthy)
        assert health.streak == 0
        forced = health.update(collapsed, forced=True)  # a fixed-option stage: not judged
        assert forced == {"option_forced": 1.0} and health.streak == 0
        assert health.update(healthy)["option_forced"] == 0.0
        for _ in range(3):
            health.update(collapsed)
        assert len(caplog.records) == 2
        assert "collapsed: one option runs 97% of the steps" in caplog.records[1].getMessage()


def test_option_health_streak_survives_a_resume(caplog):
    first = OptionHealth(patience=6)
    for _ in range(3):
        first.update(_health(0.99, 50.0))
    resumed = OptionHealth(patience=6)
    resumed.load_state_dict(first.state_dict())
    with caplog.at_level(logging.WARNING, logger="optionrl.train.diagnostics"):
        for _ in range(3):
            resumed.update(_health(0.99, 50.0))
    assert resumed.streak == 6 and len(caplog.records) == 1  # 3 + 3 batches: one warning


def test_collapsed_and_dithering_are_separate_states_with_hand_computed_health():
    # DAC-like: two options evenly used, a new execution every step
    option = torch.tensor([[0, 1, 0, 1, 1, 0, 0, 1]])
    batch = TensorDict(
        {
            "option": option,
            "is_init": torch.tensor([[True] + [False] * 7]),
            "termination": torch.tensor([[False] + [True] * 7]),
        },
        batch_size=[1, 8],
    )
    stats = option_stats(batch, 2)
    assert stats["effective_options"] == pytest.approx(2.0)  # exp(log 2)
    assert stats["option_duration"] == 1.0 and stats["option_dithering"] == 1.0
    assert stats["option_top_share"] == 0.5 and stats["option_collapsed"] == 0.0
    # one option on 7 of 8 steps (0.875 < 0.95: not collapsed); executions start at steps 0, 4
    # (re-picking option 0) and 7: 8 / 3 steps each, under 3: dithering
    batch["option"] = torch.tensor([[0, 0, 0, 0, 0, 0, 0, 1]])
    batch["termination"] = torch.tensor([[False, False, False, False, True, False, False, True]])
    stats = option_stats(batch, 2)
    u = torch.tensor([0.875, 0.125])
    assert stats["effective_options"] == pytest.approx(float(torch.exp(-(u * u.log()).sum())))
    assert stats["option_duration"] == pytest.approx(8 / 3) and stats["option_dithering"] == 1.0
    assert stats["option_collapsed"] == 0.0 and stats["option_run_length"] == 4.0
    batch["option"] = torch.zeros(1, 8, dtype=torch.long)
    stats = option_stats(batch, 2)
    assert stats["effective_options"] == 1.0 and stats["option_collapsed"] == 1.0


def test_episode_stats_reads_finished_episodes_only():
    done = torch.tensor([[0, 1, 0, 1], [0, 0, 0, 0]], dtype=torch.bool).unsqueeze(-1)
    batch = TensorDict(
        {
            "next": {
                "done": done,
                "episode_reward": torch.tensor([[1.0, 3.0, 0.5, 5.0], [9.0] * 4]).unsqueeze(-1),
                "step_count": torch.tensor([[1, 2, 1, 2], [7, 8, 9, 10]]).unsqueeze(-1),
            }
        },
        batch_size=[2, 4],
    )
    assert episode_stats(batch) == {"episodes": 2.0, "episode_return": 4.0, "episode_length": 2.0}
    batch["next", "done"] = torch.zeros_like(done)
    assert episode_stats(batch) == {}


# ---------------------------------------------------------------- task hooks
class LevelTransform(Transform):
    """A transform carrying task state (like a curriculum level)."""

    def __init__(self):
        super().__init__()
        self.level = 0

    def task_state(self):
        return {"level": self.level}

    def load_task_state(self, state):
        self.level = state["level"]

    def metrics(self):
        return {"task_level": float(self.level)}


def test_task_state_of_transformed_env_round_trips():
    env = TransformedEnv(
        FourRoomsEnv(batch_size=2, goal_change_every=1, max_steps=2), LevelTransform()
    )
    env.rollout(5, break_when_any_done=False)
    env.transform.level = 3
    state = collect_task_state(env)
    assert set(state) == {"transform0", "base.env"}  # found once each despite attr forwarding
    other = TransformedEnv(FourRoomsEnv(batch_size=2), LevelTransform())
    restore_task_state(other, state)
    assert other.transform.level == 3 and other.base_env.goal == env.base_env.goal
    with pytest.raises(ValueError, match="same env config"):
        restore_task_state(FourRoomsEnv(batch_size=2), state)


def test_task_state_reaches_serial_sub_envs():
    env = SerialEnv(2, lambda: FourRoomsEnv(batch_size=1, max_steps=1, goal_change_every=None))
    env.rollout(3, break_when_any_done=False)
    state = collect_task_state(env)
    assert sorted(state) == ["sub0.env", "sub1.env"]
    assert state["sub0.env"]["episodes_finished"] == 3
    env.close()


def test_task_metrics_from_hooks_and_batch_keys():
    env = TransformedEnv(FourRoomsEnv(batch_size=1), StepCounter())
    batch = TensorDict({"next": {"task_level": torch.tensor([[1.0], [3.0]])}}, batch_size=[2])
    metrics = task_metrics(env, batch)
    assert metrics == {"task_goal": 62.0, "task_episodes": 0.0, "task_level": 2.0}


def test_the_option_health_streak_is_part_of_the_checkpoint(tmp_path):
    from optionrl.apps.experiment import build_experiment
    from optionrl.apps.train import compose_config

    experiment = build_experiment(compose_config(["experiment=tiny"]))
    try:
        trainer = experiment.trainer(tmp_path)
        trainer.option_health.streak, trainer.option_health.warned = 4, True
        state = trainer.state_dict()
        assert state["option_health"] == {"streak": 4, "warned": True}
        resumed = experiment.trainer(tmp_path / "other")
        resumed.load_state_dict(state)
        assert (resumed.option_health.streak, resumed.option_health.warned) == (4, True)
        del state["option_health"]  # a checkpoint from before the streak was saved
        fresh = experiment.trainer(tmp_path / "third")
        fresh.load_state_dict(state)
        assert fresh.option_health.streak == 0
    finally:
        experiment.close()
