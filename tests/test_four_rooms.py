"""Four Rooms gridworld: layout, dynamics, goal moves, task-state hooks, TorchRL specs."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from optionrl_envs.four_rooms import EAST_DOORWAY, FourRoomsEnv, parse_layout, transition_table


def test_layout_has_104_cells_and_east_doorway_is_62():
    open_mask, cell_index = parse_layout()
    assert int(open_mask.sum()) == 104
    # The east doorway sits at row 7, column 9 of the classic layout.
    assert cell_index[7, 9] == EAST_DOORWAY


def test_transitions_respect_walls():
    table = transition_table()
    _, cell_index = parse_layout()
    corner = int(cell_index[1, 1])  # upper-left corner of the upper-left room
    assert table[corner, 0] == corner  # up: wall
    assert table[corner, 2] == corner  # left: wall
    assert table[corner, 1] == cell_index[2, 1]  # down
    assert table[corner, 3] == cell_index[1, 2]  # right
    doorway = EAST_DOORWAY
    assert table[doorway, 0] == cell_index[6, 9]
    assert table[doorway, 1] == cell_index[8, 9]
    assert table[doorway, 2] == doorway and table[doorway, 3] == doorway


def test_specs_and_rollout():
    env = FourRoomsEnv(batch_size=3, seed=0)
    check_env_specs(env)
    td = env.rollout(20, break_when_any_done=False)
    assert td.batch_size == torch.Size([3, 20])
    obs = td["next", "observation"]
    assert torch.equal(obs.sum(-1), torch.ones(3, 20))
    assert torch.equal(obs.argmax(-1), td["next", "cell"])


def test_deterministic_moves_and_goal_reward():
    env = FourRoomsEnv(batch_size=1, slip=0.0, seed=0)
    env.reset()
    _, cell_index = parse_layout()
    env._cell = torch.tensor([int(cell_index[6, 9])])  # just above the east doorway
    out = env.step(TensorDict({"action": torch.tensor([1])}, batch_size=[1]))["next"]
    assert out["cell"].item() == EAST_DOORWAY
    assert out["reward"].item() == 1.0
    assert out["terminated"].item() and out["done"].item() and not out["truncated"].item()


def test_slip_frequency_matches_two_thirds():
    env = FourRoomsEnv(batch_size=4000, seed=3, goal=0, goal_change_every=None)
    env.reset()
    _, cell_index = parse_layout()
    centre = int(cell_index[3, 3])
    env._cell = torch.full((4000,), centre)
    out = env.step(TensorDict({"action": torch.zeros(4000, dtype=torch.int64)}, batch_size=[4000]))
    moved_up = (out["next", "cell"] == cell_index[2, 3]).float().mean().item()
    moved_down = (out["next", "cell"] == cell_index[4, 3]).float().mean().item()
    assert abs(moved_up - 2 / 3) < 0.03  # intended move, p = 2/3
    assert abs(moved_down - 1 / 9) < 0.02  # each other move, p = 1/9


def test_truncation_after_max_steps():
    env = FourRoomsEnv(batch_size=2, max_steps=5, goal_change_every=None, seed=0)
    td = env.rollout(5, break_when_any_done=False)
    truncated = td["next", "truncated"].squeeze(-1)
    terminated = td["next", "terminated"].squeeze(-1)
    assert torch.equal(truncated[:, -1] | terminated.any(-1), torch.ones(2, dtype=torch.bool))
    assert not truncated[:, :-1].any()


def test_start_cell_never_goal():
    env = FourRoomsEnv(batch_size=5000, goal=10, seed=0)
    cells = env.reset()["cell"]
    assert not (cells == 10).any()
    assert len(torch.unique(cells)) == 103


def test_goal_moves_into_lower_right_room_after_n_episodes():
    env = FourRoomsEnv(batch_size=1, max_steps=1, goal_change_every=3, seed=0)
    env.rollout(2, break_when_any_done=False)
    assert env.goal == EAST_DOORWAY and env.episodes_finished == 2
    env.rollout(1, break_when_any_done=False)
    assert env.episodes_finished == 3
    assert env.goal in env.goal_room_cells.tolist()


def test_task_state_round_trip():
    env = FourRoomsEnv(batch_size=2, max_steps=3, goal_change_every=2, seed=5)
    env.rollout(7, break_when_any_done=False)
    state = env.task_state()
    other = FourRoomsEnv(batch_size=2, max_steps=3, goal_change_every=2, seed=99)
    other.load_task_state(state)
    assert other.goal == env.goal and other.episodes_finished == env.episodes_finished
    assert torch.equal(other.rng.get_state(), env.rng.get_state())
    assert env.metrics() == {
        "task_goal": float(env.goal),
        "task_episodes": float(env.episodes_finished),
    }
    with pytest.raises(ValueError, match="missing keys"):
        other.load_task_state({"goal": 1})


def test_a_warm_start_takes_the_goal_cell_only():
    source = FourRoomsEnv(batch_size=2, max_steps=3, goal_change_every=2, seed=5)
    source.rollout(7, break_when_any_done=False)  # the goal moved at least once
    env = FourRoomsEnv(batch_size=2, max_steps=3, goal_change_every=2, seed=99)
    rng = env.rng.get_state()
    assert env.goal != source.goal
    env.load_warm_start_state(source.task_state())
    assert env.goal == source.goal and env.episodes_finished == 0
    assert torch.equal(env.rng.get_state(), rng)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"batch_size": 0}, "batch_size"),
        ({"slip": 1.5}, "slip"),
        ({"goal": 104}, "goal"),
        ({"goal_room": "attic"}, "goal_room"),
        ({"goal_change_every": 0}, "goal_change_every"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FourRoomsEnv(**kwargs)


def test_bad_action():
    env = FourRoomsEnv(batch_size=1)
    env.reset()
    with pytest.raises(ValueError, match=r"0\.\.3"):
        env.step(TensorDict({"action": torch.tensor([7])}, batch_size=[1]))
