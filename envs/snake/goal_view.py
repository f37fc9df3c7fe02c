"""Offscreen top-down frames of a snake and its goal (the goal env's video frames)."""

from __future__ import annotations

import mujoco
import numpy as np

#: Colour of the goal marker of :class:`GoalView`.
GOAL_RGBA = (0.15, 0.75, 0.25, 1.0)


class GoalView:
    """Offscreen top-down frames of one snake and its goal: a free camera looks down on the
    midpoint of head and goal from far enough to keep both in view, and the goal is drawn as a
    green disc (the snake's model has no goal body). The renderer is made on the first frame."""

    def __init__(self, width: int = 640, height: int = 480, margin: float = 0.6) -> None:
        self.width, self.height, self.margin = width, height, margin
        self._renderer: mujoco.Renderer | None = None
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.elevation, self._camera.azimuth = -90.0, 90.0

    def frame(
        self, model: mujoco.MjModel, data: mujoco.MjData, head: np.ndarray, goal: np.ndarray
    ) -> np.ndarray:
        """RGB image (height, width, 3) uint8 of ``data`` with the goal ``goal`` (x, y) marked."""
        if self._renderer is None:
            self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        centre = (np.asarray(head) + np.asarray(goal)) / 2
        half_span = np.linalg.norm(np.asarray(goal) - np.asarray(head)) / 2 + self.margin
        fovy = np.deg2rad(model.vis.global_.fovy)
        self._camera.lookat[:] = (centre[0], centre[1], 0.0)
        self._camera.distance = max(1.0, half_span / np.tan(fovy / 2))
        scene = self._renderer.scene
        self._renderer.update_scene(data, camera=self._camera)
        if scene.ngeom < scene.maxgeom:
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=np.array([0.04, 0.002, 0.0]),
                pos=np.array([goal[0], goal[1], 0.002]),
                mat=np.eye(3).ravel(),
                rgba=np.array(GOAL_RGBA, dtype=np.float32),
            )
            scene.ngeom += 1
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
