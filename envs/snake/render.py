"""Offscreen render of the soft snake mid-slither.

``MUJOCO_GL=egl python -m optionrl_envs.snake.render [docs/snake.png]`` (headless machines need an
offscreen GL backend, ``egl`` or ``osmesa``, chosen before dm_control is imported).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from optionrl_envs.snake.config import SnakeConfig
from optionrl_envs.snake.openloop import rollout_tonic
from optionrl_envs.snake.simulator import SnakeSim
from optionrl_envs.snake.suite import SnakePhysics


def render_snake(
    config: SnakeConfig | None = None,
    seconds: float = 6.0,
    width: int = 800,
    height: int = 450,
    camera: str = "tracking",
) -> np.ndarray:
    """RGB image (height, width, 3) uint8 of the snake after ``seconds`` of slithering with
    constant tonic inputs 1 at K_f = 1, seen from the camera ``camera`` ("tracking" or "top")."""
    config = config or SnakeConfig()
    physics = SnakePhysics.from_config(config)
    sim = SnakeSim(config, models=[physics.model.ptr], datas=[physics.data.ptr])
    n_steps = round(seconds / config.control_timestep)
    rollout_tonic(sim, np.ones((1, 2 * config.n_links)), 1.0, n_steps)
    physics.forward()
    return physics.render(height=height, width=width, camera_id=camera)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", default="docs/snake.png")
    parser.add_argument("--seconds", type=float, default=6.0)
    args = parser.parse_args(argv)
    from PIL import Image

    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    Image.fromarray(render_snake(seconds=args.seconds)).save(args.out)
    print(args.out)


if __name__ == "__main__":
    main()
