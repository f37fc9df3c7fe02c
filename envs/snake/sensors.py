"""Batched observation functions of the snake from stacked qpos / qvel / act (paper Sec. II).

All functions take arrays with a leading batch dimension B and return float64 arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from optionrl_envs.snake.model import SnakeLayout

# The head's free joint: qpos[0:3] position, qpos[3:7] quaternion (w, x, y, z);
# qvel[0:3] world-frame linear velocity of the head origin.
HEAD_POS = slice(0, 2)
HEAD_QUAT = slice(3, 7)
HEAD_VEL = slice(0, 2)


def head_position(qpos: np.ndarray) -> np.ndarray:
    """Planar head position h(t), (B, 2)."""
    return qpos[:, HEAD_POS].copy()


def head_velocity(qvel: np.ndarray) -> np.ndarray:
    """Planar head velocity, (B, 2) (world frame)."""
    return qvel[:, HEAD_VEL].copy()


def heading(qpos: np.ndarray) -> np.ndarray:
    """Yaw of the head's +x axis: atan2(2(wz + xy), 1 - 2(y^2 + z^2)), (B,)."""
    w, x, y, z = (qpos[:, 3 + k] for k in range(4))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def curvatures(qpos: np.ndarray, layout: SnakeLayout) -> np.ndarray:
    """Link curvatures kappa_i = delta_i / l_i (paper Sec. II), (B, n).

    delta_i is the link's total bend, the sum of its segment hinge angles (= its tendon length);
    l_i is the rest midline length ``layout.link_length`` (the soft links are inextensible here).
    """
    return qpos[:, layout.bend_qpos].sum(axis=-1) / layout.link_length


def chamber_pressures(act: np.ndarray, layout: SnakeLayout) -> np.ndarray:
    """Chamber pressures (psi units) [extensor1, flexor1, ...], (B, 2n): lagged actuator state."""
    return act[:, layout.chamber_act]


def com_position(datas: Sequence[mujoco.MjData]) -> np.ndarray:
    """Planar centre of mass of each whole snake, (B, 2): MuJoCo's ``subtree_com`` of body 1,
    the head's free body, whose subtree is the whole snake (computed by ``mj_forward`` /
    ``mj_step``)."""
    return np.stack([d.subtree_com[1, :2] for d in datas])
