"""Four Rooms gridworld (Sutton, Precup & Singh 1999), as used by Bacon, Harb & Precup (2017).

A natively batched TorchRL ``EnvBase``: ``batch_size=[n]`` runs ``n`` independent walkers that share
one goal cell. Dynamics follow the option-critic paper's benchmark:

- 104 open cells in four rooms joined by four doorways (``LAYOUT``); the observation is the one-hot
  code of the walker's cell (a tabular representation, as in Bacon et al.);
- 4 actions (up, down, left, right); the intended move happens with probability ``1 - slip``
  (default 2/3) and each of the other three moves with probability ``slip / 3``; moves into a wall
  leave the walker in place;
- reward 1 on entering the goal cell (the episode terminates there), 0 otherwise; episodes are
  truncated after ``max_steps`` steps;
- the start cell is uniform over the open cells other than the goal;
- the goal starts in the east doorway (cell 62) and, after every ``goal_change_every`` finished
  episodes (counted over the whole batch), moves to a uniformly drawn cell of ``goal_room``
  (the lower-right room in Bacon et al.), so the agent has to re-learn.

Actions are integers in 0..3 (anything else is an error, never truncated). A walker whose episode
ended must be reset (``_reset`` mask, as TorchRL collectors and ``step_and_maybe_reset`` do)
before it steps again; stepping it, or stepping before the first reset, is an error.

Task state (goal cell, finished-episode count, RNG) is exposed through ``task_state()`` /
``load_task_state()`` and scalar task metrics through ``metrics()``: the generic task hooks that the
optionrl trainer checkpoints and logs (``optionrl.train.task_hooks``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from optionrl_envs.checks import check_int

LAYOUT = """\
wwwwwwwwwwwww
w     w     w
w     w     w
w           w
w     w     w
w     w     w
ww wwww     w
w     www www
w     w     w
w     w     w
w           w
w     w     w
wwwwwwwwwwwww"""

# (row, col) offsets of actions 0..3 = up, down, left, right.
MOVES = torch.tensor([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=torch.int64)

#: Index (row-major over open cells) of the east doorway, the goal of Bacon et al. (2017).
EAST_DOORWAY = 62

#: Room of each quadrant: rows/cols strictly inside these bounds (walls excluded).
#: Colours of :meth:`FourRoomsEnv.render_frame`.
WALL_RGB, FLOOR_RGB, GOAL_RGB, WALKER_RGB = (
    (40, 40, 48),
    (235, 235, 230),
    (40, 170, 80),
    (210, 50, 40),
)

ROOMS = {
    "upper_left": (slice(1, 6), slice(1, 6)),
    "upper_right": (slice(1, 7), slice(7, 12)),
    "lower_left": (slice(7, 12), slice(1, 6)),
    "lower_right": (slice(8, 12), slice(7, 12)),
}


def parse_layout(layout: str = LAYOUT) -> tuple[torch.Tensor, torch.Tensor]:
    """Return ``(open_mask [H, W] bool, cell_index [H, W] int64)``; walls get index -1."""
    rows = layout.splitlines()
    width = len(rows[0])
    if any(len(r) != width for r in rows):
        raise ValueError("layout rows must all have the same length")
    open_mask = torch.tensor([[ch != "w" for ch in r] for r in rows], dtype=torch.bool)
    cell_index = torch.full(open_mask.shape, -1, dtype=torch.int64)
    cell_index[open_mask] = torch.arange(int(open_mask.sum()))
    return open_mask, cell_index


def transition_table(layout: str = LAYOUT) -> torch.Tensor:
    """``next_cell[c, a]``: the cell reached from open cell ``c`` by a successful move ``a``."""
    open_mask, cell_index = parse_layout(layout)
    coords = open_mask.nonzero()  # [n_cells, 2], row-major = cell order
    target = coords[:, None, :] + MOVES[None, :, :]
    target_open = open_mask[target[..., 0], target[..., 1]]
    moved = cell_index[target[..., 0], target[..., 1]]
    stay = torch.arange(coords.shape[0])[:, None].expand_as(moved)
    return torch.where(target_open, moved, stay)


class FourRoomsEnv(EnvBase):
    """Batched Four Rooms gridworld; see the module docstring for the dynamics."""

    def __init__(
        self,
        batch_size: int = 1,
        *,
        max_steps: int = 1000,
        slip: float = 1.0 / 3.0,
        goal: int = EAST_DOORWAY,
        goal_change_every: int | None = 1000,
        goal_room: str = "lower_right",
        seed: int | None = None,
        device: str | torch.device = "cpu",
    ) -> None:
        batch_size = check_int(
            "batch_size", batch_size, 1, "give the number of walkers (env.num_envs in the configs)"
        )
        max_steps = check_int("max_steps", max_steps, 1, "give the episode's step limit")
        if not 0.0 <= slip <= 1.0:
            raise ValueError(f"slip must be a probability in [0, 1], got {slip}")
        if goal_change_every is not None and goal_change_every < 1:
            raise ValueError(f"goal_change_every must be >= 1 or None, got {goal_change_every}")
        if goal_room not in ROOMS:
            raise ValueError(f"goal_room must be one of {sorted(ROOMS)}, got {goal_room!r}")
        super().__init__(device=device, batch_size=torch.Size([batch_size]))
        self.next_cell = transition_table().to(self.device)
        self.n_cells = self.next_cell.shape[0]
        if not 0 <= goal < self.n_cells:
            raise ValueError(f"goal must be an open-cell index in [0, {self.n_cells}), got {goal}")
        _, cell_index = parse_layout()
        room = cell_index[ROOMS[goal_room]]
        self.goal_room_cells = room[room >= 0].to(self.device)
        self.max_steps = max_steps
        self.slip = slip
        self.goal_change_every = goal_change_every
        self.goal = goal
        self.episodes_finished = 0
        self.rng = torch.Generator(device=self.device)
        self.rng.manual_seed(0 if seed is None else seed)
        self._cell = torch.zeros(batch_size, dtype=torch.int64, device=self.device)
        self._steps = torch.zeros(batch_size, dtype=torch.int64, device=self.device)
        # walkers that must be reset before their next step: all before the first reset, then
        # those whose episode ended at the last step
        self._needs_reset = torch.ones(batch_size, dtype=torch.bool, device=self.device)
        self._make_specs()

    def _make_specs(self) -> None:
        b = self.batch_size
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*b, self.n_cells), dtype=torch.float32),
            cell=Unbounded(shape=b, dtype=torch.int64),
            shape=b,
        )
        self.action_spec = Categorical(4, shape=b, dtype=torch.int64)
        self.reward_spec = Unbounded(shape=(*b, 1), dtype=torch.float32)
        flag = Categorical(2, shape=(*b, 1), dtype=torch.bool)
        self.done_spec = Composite(
            done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(), shape=b
        )

    # ----------------------------------------------------------------- task-state hooks
    def task_state(self) -> dict[str, Any]:
        """Task state for checkpoints: goal cell, finished episodes, RNG state."""
        return {
            "goal": self.goal,
            "episodes_finished": self.episodes_finished,
            "rng": self.rng.get_state(),
        }

    def load_task_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`task_state` returned."""
        missing = {"goal", "episodes_finished", "rng"} - set(state)
        if missing:
            raise ValueError(f"FourRoomsEnv state is missing keys {sorted(missing)}")
        self.goal = int(state["goal"])
        self.episodes_finished = int(state["episodes_finished"])
        self.rng.set_state(state["rng"])

    def load_warm_start_state(self, state: dict[str, Any]) -> None:
        """From another run's :meth:`task_state`: its goal cell (this run counts its own
        episodes to the next goal change and draws its own goals)."""
        self.goal = int(state["goal"])

    def render_frame(self, pixels_per_cell: int = 16) -> np.ndarray:
        """RGB image (uint8) of the grid: walls dark, open cells light, the goal green and the
        walkers red (the ``render_frame`` hook that ``optionrl.train.video`` records)."""
        open_mask, _ = parse_layout()
        image = np.where(open_mask.numpy()[..., None], FLOOR_RGB, WALL_RGB).astype(np.uint8)
        coords = open_mask.nonzero().numpy()
        image[tuple(coords[self.goal])] = GOAL_RGB
        for cell in self._cell.cpu().numpy():
            image[tuple(coords[cell])] = WALKER_RGB
        return np.kron(image, np.ones((pixels_per_cell, pixels_per_cell, 1), dtype=np.uint8))

    def metrics(self) -> dict[str, float]:
        """Scalar task metrics for the trainer's logger."""
        return {"task_goal": float(self.goal), "task_episodes": float(self.episodes_finished)}

    # ----------------------------------------------------------------- dynamics
    def _observe(self, cell: torch.Tensor) -> torch.Tensor:
        return torch.nn.functional.one_hot(cell, self.n_cells).to(torch.float32)

    def _random_start(self, n: int) -> torch.Tensor:
        """Uniform over open cells other than the goal."""
        draw = torch.randint(0, self.n_cells - 1, (n,), generator=self.rng, device=self.device)
        return draw + (draw >= self.goal).to(torch.int64)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        reset = None if tensordict is None else tensordict.get("_reset", None)
        mask = (
            torch.ones(self.batch_size, dtype=torch.bool, device=self.device)
            if reset is None
            else reset.reshape(self.batch_size)
        )
        n = int(mask.sum())
        if n:
            self._cell = self._cell.clone()
            self._cell[mask] = self._random_start(n)
            self._steps = torch.where(mask, 0, self._steps)
            self._needs_reset = self._needs_reset & ~mask
        done = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                "observation": self._observe(self._cell),
                "cell": self._cell.clone(),
                "done": done,
                "terminated": done.clone(),
                "truncated": done.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _actions(self, tensordict: TensorDictBase) -> torch.Tensor:
        """The (B,) int64 actions: one integer in 0..3 per walker (integral floats pass)."""
        action = tensordict.get("action")
        if action.numel() != self.batch_size[0]:
            raise ValueError(
                f"action must hold one index in 0..3 per walker, shape {tuple(self.batch_size)}, "
                f"got shape {tuple(action.shape)}; pass categorical indices, not one-hot vectors"
            )
        action = action.reshape(self.batch_size)
        integral = not action.is_floating_point() or bool((action == action.round()).all())
        if not integral or ((action < 0) | (action > 3)).any():
            raise ValueError(
                f"action must be an integer in 0..3 (up, down, left, right), got "
                f"{action.tolist()}; pass int64 action indices from the action spec"
            )
        return action.to(torch.int64)

    def _check_not_done(self) -> None:
        """A walker whose episode ended must be reset before it steps again."""
        if self._needs_reset.any():
            walkers = self._needs_reset.nonzero().flatten().tolist()
            raise ValueError(
                f"walkers {walkers} must be reset before they step, got a step of walkers whose "
                "episode ended (or that were never reset); call env.reset(td) with td['_reset'] "
                "marking them, or step with env.step_and_maybe_reset / a collector, which do it"
            )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = self._actions(tensordict)
        self._check_not_done()
        n = self.batch_size[0]
        slipped = torch.rand(n, generator=self.rng, device=self.device) < self.slip
        # A slip picks one of the three *other* actions uniformly.
        other = (action + torch.randint(1, 4, (n,), generator=self.rng, device=self.device)) % 4
        taken = torch.where(slipped, other, action)
        self._cell = self.next_cell[self._cell, taken]
        self._steps = self._steps + 1
        terminated = self._cell == self.goal
        truncated = (self._steps >= self.max_steps) & ~terminated
        self._needs_reset = terminated | truncated
        self._count_episodes(int(self._needs_reset.sum()))
        return TensorDict(
            {
                "observation": self._observe(self._cell),
                "cell": self._cell.clone(),
                "reward": terminated.to(torch.float32).unsqueeze(-1),
                "terminated": terminated.unsqueeze(-1),
                "truncated": truncated.unsqueeze(-1),
                "done": (terminated | truncated).unsqueeze(-1),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _count_episodes(self, finished: int) -> None:
        """Advance the episode counter; move the goal at each multiple of ``goal_change_every``."""
        before = self.episodes_finished
        self.episodes_finished += finished
        every = self.goal_change_every
        if every is not None and self.episodes_finished // every > before // every:
            pick = torch.randint(
                0, len(self.goal_room_cells), (1,), generator=self.rng, device=self.device
            )
            self.goal = int(self.goal_room_cells[pick])

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(0 if seed is None else seed)
