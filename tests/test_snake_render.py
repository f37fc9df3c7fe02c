"""Offscreen rendering of the snake (skipped without an offscreen GL backend)."""

import mujoco
import numpy as np
import pytest

from optionrl_envs.snake import SnakeConfig
from optionrl_envs.snake.render import render_snake


def _gl_unavailable_reason() -> str | None:
    try:
        context = mujoco.GLContext(16, 16)
        context.make_current()
        context.free()
    except Exception as error:  # backend libraries missing or no device
        return f"no offscreen GL backend (set MUJOCO_GL=egl or osmesa): {error}"
    return None


def test_render_small_image_shows_the_snake():
    reason = _gl_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    image = render_snake(SnakeConfig(), seconds=0.5, width=160, height=90)
    assert image.shape == (90, 160, 3) and image.dtype == np.uint8
    r, g, b = (image[..., k].astype(int) for k in range(3))
    orange = (r > 150) & (r - b > 80) & (g > 60)  # the soft links' material
    assert orange.sum() > 20


def test_goal_env_frame_shows_the_snake_and_its_goal():
    reason = _gl_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    from optionrl_envs.tasks.evaluation import goal_env
    from optionrl_envs.tasks.snake_goal import load_curriculum, make_snake_goal_env

    env = make_snake_goal_env(1, load_curriculum("quick"), seed=0)
    env.reset()
    image = goal_env(env).render_frame()
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    r, g, b = (image[..., k].astype(int) for k in range(3))
    assert ((g > 150) & (g - r > 80) & (g - b > 50)).sum() > 50  # the green goal disc
    assert ((r > 150) & (r - b > 80) & (g > 60)).sum() > 20  # the snake's orange links
    env.close()
