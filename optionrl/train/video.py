"""Video of a policy: frames from the env's ``render_frame`` hook, written as an MP4.

Any object in the env stack (:func:`optionrl.env_stack.env_stack`: the env, its base envs,
transforms, serial sub-envs) may define ``render_frame() -> np.ndarray``, an RGB image
``(height, width, 3)`` of ``uint8`` showing the current state (the snake goal env renders its
first snake offscreen with the goal marked; Four Rooms draws the grid). :func:`record_video`
rolls the policy out deterministically, one frame per step, and writes the MP4 with imageio's
ffmpeg plugin (``imageio-ffmpeg`` ships the encoder binary).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import torch
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from optionrl.env_stack import env_stack, hook


def frame_renderer(env: EnvBase) -> Callable[[], np.ndarray]:
    """The first ``render_frame`` hook in ``env``'s stack; ``ValueError`` if there is none."""
    for _, obj in env_stack(env):
        render = hook(obj, "render_frame")
        if render is not None:
            return render
    raise ValueError(
        f"{type(env).__name__} has no render_frame() hook in its stack, so no video can be made; "
        "give the env (or a transform) a render_frame() returning an RGB uint8 image"
    )


def record_video(
    env: EnvBase, policy: Callable, path: str | Path, *, steps: int, fps: int = 20
) -> Path:
    """Roll ``policy`` out deterministically for ``steps`` steps (episodes restart as they end)
    and write one frame per step (plus the first) to the MP4 ``path``; return the path."""
    if steps < 1:
        raise ValueError(f"video steps must be >= 1, got {steps}")
    render = frame_renderer(env)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset()
        frames = [render()]
        for _ in range(steps):
            _, td = env.step_and_maybe_reset(policy(td))  # done envs restart
            frames.append(render())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # macro_block_size=1: keep the frame size as rendered (no silent resize to multiples of 16)
    iio.imwrite(
        path, np.stack(frames).astype(np.uint8), fps=fps, codec="libx264", macro_block_size=1
    )
    return path
