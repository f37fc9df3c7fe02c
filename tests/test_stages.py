"""Stage schedule: plateau detection, exit conditions, freezing, state round-trip."""

from types import SimpleNamespace

import pytest
import torch
from torch import nn
from torchrl.data import Bounded
from torchrl.envs import TransformedEnv

from optionrl import build_option_agent, make_option_transforms
from optionrl.modules import PART_NAMES, StageBehaviour
from optionrl.objectives import PPOCLoss
from optionrl.stages import PlateauSpec, PlateauTracker, Stage, StageSchedule
from optionrl_envs.four_rooms import FourRoomsEnv


def test_plateau_hand_made_series():
    # window 2 -> smoothed series: -, 1.5, 2.5, 3.0, 3.05, 3.0, 3.0
    tracker = PlateauTracker(PlateauSpec("r", patience=3, min_delta=0.1, window=2))
    series = [1.0, 2.0, 3.0, 3.0, 3.1, 2.9, 3.1]
    flags = [tracker.update(x) for x in series]
    # best: 1.5 (k=1), 2.5 (k=2), 3.0 (k=3); 3.05, 3.0, 3.0 are within min_delta -> 3 misses.
    assert flags == [False, False, False, False, False, False, True]
    assert tracker.best == pytest.approx(3.0)


def test_plateau_improvement_resets_patience_and_min_mode():
    tracker = PlateauTracker(PlateauSpec("loss", patience=2, mode="min"))
    assert [tracker.update(x) for x in [5.0, 5.0, 4.0, 4.0, 4.0]] == [
        False,
        False,
        False,
        False,
        True,
    ]


def test_plateau_rejects_bad_spec():
    with pytest.raises(ValueError, match="patience"):
        PlateauSpec("r", patience=0)
    with pytest.raises(ValueError, match="mode"):
        PlateauSpec("r", mode="up")


class FakeAgent:
    """Four linear parts named like the contract's, plus an executor with the stage overrides."""

    def __init__(self) -> None:
        self.parts = nn.ModuleDict({p: nn.Linear(3, 1) for p in PART_NAMES})
        self.executor = SimpleNamespace(stage_behaviour=StageBehaviour())

    def set_trainable(self, name: str, trainable: bool) -> None:
        self.parts[name].requires_grad_(trainable)


def paper_like_schedule(**stage1) -> StageSchedule:
    return StageSchedule(
        [
            Stage(
                "fixed_option",
                train=("intra_option_policy", "critic"),
                fixed_option=1,
                termination_enabled=False,
                **stage1,
            ),
            Stage("full"),
        ]
    )


def test_frozen_parts_get_no_gradient():
    agent = FakeAgent()
    schedule = paper_like_schedule(max_frames=10)
    schedule.apply(agent)
    behaviour = agent.executor.stage_behaviour
    assert behaviour.fixed_option == 1 and behaviour.termination_enabled is False
    loss = sum(m(torch.ones(2, 3)).sum() for m in agent.parts.values())
    loss.backward()
    for name, module in agent.parts.items():
        has_grad = module.weight.grad is not None
        assert has_grad == (name in ("intra_option_policy", "critic")), name
    schedule.update(frames=10, episodes=0, metrics={})
    schedule.apply(agent)
    behaviour = agent.executor.stage_behaviour
    assert behaviour.fixed_option is None and behaviour.termination_enabled is True
    assert all(p.requires_grad for p in agent.parts.parameters())


def test_frame_and_episode_budgets_count_from_stage_start():
    schedule = StageSchedule([Stage("a", max_frames=100), Stage("b", max_episodes=3), Stage("c")])
    assert not schedule.update(99, 0, {})
    assert schedule.update(100, 5, {})
    assert schedule.current.name == "b"
    assert not schedule.update(200, 7, {})  # 2 episodes since stage start
    assert schedule.update(300, 8, {})
    assert schedule.current.name == "c" and schedule.current.is_final
    assert not schedule.update(10**9, 10**9, {})
    assert [t["to"] for t in schedule.transitions] == ["b", "c"]
    assert schedule.transitions[0]["reason"] == "100 frames"


def test_until_ends_the_stage_when_a_metric_reaches_its_value():
    plateau = (PlateauSpec("level", patience=100),)
    schedule = StageSchedule([Stage("a", until={"passed": 1.0}, plateau=plateau), Stage("b")])
    assert not schedule.current.is_final
    assert not schedule.update(1, 1, {"level": 3.0})  # missing: no exit
    assert not schedule.update(2, 2, {"level": 4.0, "passed": 0.0})
    assert schedule.update(3, 3, {"level": 4.0, "passed": 1.0})  # long before the plateau
    assert schedule.current.name == "b"
    assert schedule.transitions[-1]["reason"] == "passed = 1"
    stage = Stage.from_config({"name": "x", "until": {"task_passed_final": 1}})
    assert stage.until == {"task_passed_final": 1}
    with pytest.raises(ValueError, match=r"until\.task_level must be a number"):
        Stage.from_config({"name": "x", "until": {"task_level": "high"}})


def test_plateau_of_all_metrics_needed_and_missing_metric_skipped():
    plateau = (PlateauSpec("level", patience=2), PlateauSpec("reward", patience=2))
    schedule = paper_like_schedule(plateau=plateau)
    assert not schedule.update(1, 1, {"level": 1.0, "reward": 1.0})
    assert not schedule.update(2, 2, {"level": 1.0, "reward": 2.0})
    assert not schedule.update(3, 3, {"level": 1.0})  # level plateaued, reward not updated
    assert not schedule.update(4, 4, {"level": 1.0, "reward": 2.0})
    assert schedule.update(5, 5, {"level": 1.0, "reward": 2.0})
    assert "plateau of level, reward" in schedule.transitions[-1]["reason"]


def test_state_round_trip_mid_plateau():
    schedule = StageSchedule.from_config(
        [
            {"name": "s1", "max_frames": 50},
            {"name": "s2", "plateau": {"metric": "r", "patience": 3, "window": 2}},
            {"name": "s3"},
        ]
    )
    schedule.update(60, 1, {})
    # window 2 -> smoothed 1.5, 2.0 (best), 2.0 (1st report without improvement)
    for x in [1.0, 2.0, 2.0, 2.0]:
        schedule.update(70, 2, {"r": x})
    state = schedule.state_dict()
    clone = StageSchedule.from_config(
        [
            {"name": "s1", "max_frames": 50},
            {"name": "s2", "plateau": {"metric": "r", "patience": 3, "window": 2}},
            {"name": "s3"},
        ]
    )
    clone.load_state_dict(state)
    assert clone.state_dict() == state
    # Both continue identically: two more non-improving reports (patience 3) end stage s2.
    for sched in (schedule, clone):
        assert not sched.update(80, 3, {"r": 2.0})
        assert sched.update(90, 4, {"r": 2.0})
        assert sched.current.name == "s3"


def test_load_state_with_other_schedule_is_a_clear_error():
    state = StageSchedule([Stage("a", max_frames=1), Stage("b")]).state_dict()
    with pytest.raises(ValueError, match="does not match"):
        StageSchedule([Stage("x")]).load_state_dict(state)


def test_resolve_option_by_feature_value():
    schedule = StageSchedule([Stage("s1", fixed_option_feature=1.0, max_frames=1), Stage("s2")])
    schedule.resolve([0.45, 0.75, 1.0, 1.05], n_options=4)
    assert schedule.current.fixed_option == 2
    bad = StageSchedule([Stage("s1", fixed_option_feature=0.9)])
    with pytest.raises(ValueError, match=r"0\.9 is not in the option table"):
        bad.resolve([0.45, 1.0], n_options=2)
    with pytest.raises(ValueError, match="not a valid option index"):
        StageSchedule([Stage("s1", fixed_option=4)]).resolve(None, n_options=4)


def test_a_stage_owns_its_behaviour_and_apply_hands_it_to_the_executor():
    stage = Stage("s1", fixed_option=1, termination_enabled=False, max_frames=1)
    assert stage.behaviour == StageBehaviour(fixed_option=1, termination_enabled=False)
    assert Stage("s2").behaviour == StageBehaviour()
    agent = build_option_agent(3, Bounded(-1.0, 1.0, shape=(1,)), 2, hidden=(8,))
    schedule = StageSchedule([stage, Stage("s2")])
    schedule.apply(agent)
    assert agent.executor.stage_behaviour == stage.behaviour
    assert agent.executor.fixed_option == 1 and agent.executor.termination_enabled is False
    schedule.apply(agent, index=1)
    assert agent.executor.stage_behaviour == StageBehaviour()
    with pytest.raises(ValueError, match="not a valid option index"):  # checked on resolve
        StageSchedule([Stage("s", fixed_option=2)]).resolve(None, n_options=2)
    with pytest.raises(ValueError, match=r"fixed_option must be None or an int in \[0, 1\]"):
        StageSchedule([Stage("s", fixed_option=2)]).apply(agent)  # and by the executor
    unresolved = Stage("s", fixed_option_feature=1.0)
    with pytest.raises(ValueError, match="resolve the schedule"):
        unresolved.behaviour  # noqa: B018


def test_bad_stage_configs():
    with pytest.raises(ValueError, match="unknown parts"):
        Stage("s", train=("policy",))
    with pytest.raises(ValueError, match="not both"):
        Stage("s", fixed_option=0, fixed_option_feature=1.0)
    with pytest.raises(ValueError, match="unique"):
        StageSchedule([Stage("s"), Stage("s")])
    with pytest.raises(ValueError, match="bad stage config"):
        Stage.from_config({"name": "s", "patience": 3})


def test_real_agent_frozen_parts_get_no_gradient_from_ppoc_loss():
    env = TransformedEnv(FourRoomsEnv(batch_size=4, max_steps=5), make_option_transforms(3))
    agent = build_option_agent(104, env.full_action_spec_unbatched["action"], 3, hidden=(8,))
    loss = PPOCLoss(agent)
    schedule = StageSchedule(
        [
            Stage(
                "s1",
                train=("intra_option_policy", "critic"),
                fixed_option=2,
                termination_enabled=False,
                max_frames=1,
            ),
            Stage("s2"),
        ]
    )

    def grads_after_one_loss():
        for p in agent.parameters():
            p.grad = None
        batch = env.rollout(12, agent.executor, break_when_any_done=False)
        with torch.no_grad():
            loss.value_estimator(batch)
        out = loss(batch.reshape(-1))
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        return {
            part: any(
                p.grad is not None and p.grad.abs().sum() > 0 for p in agent.parameters_of(part)
            )
            for part in PART_NAMES
        }, batch

    schedule.apply(agent)
    got, batch = grads_after_one_loss()
    assert (batch["option"] == 2).all() and not batch["termination"].any()
    assert got == {
        "intra_option_policy": True,
        "critic": True,
        "termination": False,
        "option_policy": False,
    }
    schedule.update(frames=1, episodes=0, metrics={})
    schedule.apply(agent)
    got, _ = grads_after_one_loss()
    assert all(got.values()), got
