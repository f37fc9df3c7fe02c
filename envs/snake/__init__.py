"""dm_control / MuJoCo soft snake driven by a Matsuoka CPG (paper Sec. II-IV, docs/design.md §5).

- :class:`SnakeConfig`: every physical and timing parameter (calibrated defaults).
- :func:`build_mjcf` / :func:`build_model`: the programmatic MJCF model.
- :class:`SnakeSim`: the shared batched core (CPG actuation, physics, sensors, divergence).
- :class:`SnakeTask` / :class:`TaskStep`: the batched task protocol every face calls (``reset``,
  ``observe``, ``step``); :class:`ForwardLocomotion` implements it.
- :func:`load` / :class:`OpenLoopLocomotion`: the dm_control face.
- :class:`SnakeEnv`: the batched TorchRL face.
"""

from optionrl_envs.snake.actuation import CpgDrive, chamber_commands
from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.model import SnakeLayout, build_mjcf, build_model
from optionrl_envs.snake.simulator import SnakeSim
from optionrl_envs.snake.suite import OpenLoopLocomotion, SnakePhysics, load
from optionrl_envs.snake.task_protocol import ForwardLocomotion, SnakeTask, TaskStep
from optionrl_envs.snake.torchrl_env import SnakeEnv

__all__ = [
    "CpgDrive",
    "ForwardLocomotion",
    "OpenLoopLocomotion",
    "SnakeConfig",
    "SnakeEnv",
    "SnakeLayout",
    "SnakePhysics",
    "SnakeSim",
    "SnakeTask",
    "TaskStep",
    "build_mjcf",
    "build_model",
    "chamber_commands",
    "load",
]
