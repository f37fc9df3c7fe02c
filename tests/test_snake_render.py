"""Offscreen rendering of the snake (skipped without an offscreen GL backend)."""

import numpy as np
import pytest

from envs.snake import SnakeConfig
from envs.snake.render import render_snake


def test_render_small_image_shows_the_snake():
    try:
        image = render_snake(SnakeConfig(), seconds=0.5, width=160, height=90)
    except Exception as error:  # no EGL/OSMesa: dm_control or mujoco fail to make a context
        pytest.skip(f"no offscreen GL backend available (set MUJOCO_GL=egl or osmesa): {error}")
    assert image.shape == (90, 160, 3) and image.dtype == np.uint8
    r, g, b = (image[..., k].astype(int) for k in range(3))
    orange = (r > 150) & (r - b > 80) & (g > 60)  # the soft links' material
    assert orange.sum() > 20
